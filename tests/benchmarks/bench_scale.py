"""Scaling benchmark (issue 7): bake time and peak memory against triangle count.

    python tests/benchmarks/bench_scale.py [--sizes 2 4 8] [--cells 6] [--error 0.01] [--out CSV]

A generated interior: a row of rooms (4 x 3 x 2.5 m) joined by doorways in 10 cm walls,
each with a lamp under its ceiling and three subdivided boxes standing on the floor; the
camera stands in the first room looking through the door. The bake points are the face
corners (as Cycles' vertex bake). Every size runs in its own process, so the peak resident
memory (ru_maxrss) is that bake's alone. Prints a markdown table and the fitted exponent of
time ~ triangles^k. The error is the bake's own estimate; bench_scale_cycles.py measures the
in-view error against Cycles.

Before 2026-12-22 the walls between rooms were two coincident sheets, the boxes had bottoms
on the floor (both ill-posed for Cycles), the rooms' floors, ceilings and walls faced out of
the room (so their bake points evaluated the unlit outside, and no camera saw them: the bake
gathered there nothing) and the points were 3 per triangle: 197 310 triangles at 53 rooms
then, 192 168 now.
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path[:0] = [str(ROOT), str(ROOT / "tests" / "benchmarks")]

ROOM = np.array([4.0, 3.0, 2.5])
DOOR = (1.1, 0.9, 2.0)  # y from, width, height
WALL = 0.1  # thickness of the walls between rooms (coincident sheets would be ill-posed for Cycles)


def interior_bench(rooms: int, cells: int):
    """BenchScene of `rooms` rooms along x; walls cut into cells x cells quads per room face.
    One object per grid (named room, surface), so a Cycles bake can take only the grids a camera sees."""
    from bench_scenes import BenchScene, make_camera, obj, rect, rect_cells

    objects = []

    def grid(name, origin, u, v, n, rho, emit=(0.0, 0.0, 0.0)):
        objects.append(obj(name, rect(origin, u, v, n, n), rho, emit))

    L, W, H = ROOM
    k = max(1, cells // 3)
    for r in range(rooms):
        x0 = r * L
        # the room's shell faces into the room (normal u x v): the side a vertex bake evaluates
        grid(f"r{r}_floor", (x0, 0, 0), (L, 0, 0), (0, W, 0), cells, (0.7, 0.7, 0.7))  # +z
        grid(f"r{r}_ceiling", (x0, 0, H), (0, W, 0), (L, 0, 0), cells, (0.8, 0.8, 0.8))  # -z
        grid(f"r{r}_wall_y0", (x0, 0, 0), (0, 0, H), (L, 0, 0), cells, (0.6, 0.5, 0.4))  # +y
        grid(f"r{r}_wall_yW", (x0, W, 0), (L, 0, 0), (0, 0, H), cells, (0.4, 0.5, 0.6))  # -y
        if r == 0:
            grid("r0_end_wall", (0, 0, 0), (0, W, 0), (0, 0, H), cells, (0.6, 0.6, 0.6))  # +x
        # the wall at the room's far end: solid for the last room, else a doorway through a wall
        # WALL thick (its two sheets face their rooms; jambs and a lintel close the opening)
        xe = x0 + L
        y0, dw, dh = DOOR
        if r == rooms - 1:
            grid(f"r{r}_far_wall", (xe, 0, 0), (0, 0, H), (0, W, 0), cells, (0.6, 0.6, 0.6))  # -x
        else:
            parts = [((0, 0), (y0, H)), ((y0 + dw, 0), (W - y0 - dw, H)), ((y0, dh), (dw, H - dh))]
            for room, x, sign in ((r, xe - WALL / 2, -1), (r + 1, xe + WALL / 2, 1)):
                for p, ((py, pz), (sy, sz)) in enumerate(parts):
                    u, v = np.array([0, sy, 0.0]), np.array([0, 0, sz])
                    uv = (u, v) if sign > 0 else (v, u)  # normal +x into room r + 1, -x into room r
                    grid(f"r{room}_{'far' if sign < 0 else 'near'}_door_wall{p}", (x, py, pz), *uv, max(1, cells // 2), (0.6, 0.6, 0.6))
            xa, t, cell = xe - WALL / 2, np.array([WALL, 0, 0]), W / cells
            for name, o, u, v in (("jamb0", (xa, y0, 0), (0, 0, dh), t), ("jamb1", (xa, y0 + dw, 0), t, (0, 0, dh)),
                                  ("lintel", (xa, y0, dh), (0, dw, 0), t)):
                objects.append(obj(f"r{r}_door_{name}", rect_cells(o, u, v, cell), (0.6, 0.6, 0.6)))
        grid(f"r{r}_lamp", (x0 + 1.6, 1.2, H - 0.05), (0, 0.6, 0), (0.8, 0, 0), 1, (0, 0, 0), (12.0, 12.0, 12.0))
        for b, (bx, by, sx, sy, sz) in enumerate(((0.6, 0.4, 0.8, 0.5, 0.8), (2.4, 1.9, 0.9, 0.7, 0.5),
                                                  (1.4, 2.1, 0.5, 0.5, 1.2))):
            lo, hi = np.array([x0 + bx, by, 0]), np.array([x0 + bx + sx, by + sy, sz])
            X, Y, Z = np.diag(hi - lo)  # five faces, normals out (as bench_scenes.box_faces)
            for f, (o, u, v) in enumerate(((lo + Z, X, Y), (lo, X, Z), (lo + Y, Z, X), (lo, Z, Y), (lo + X, Y, Z))):
                grid(f"r{r}_box{b}_{f}", o, u, v, k, (0.5, 0.4, 0.3))  # no bottom: it lies on the floor
    cam = make_camera((0.4, 0.4, 1.6), (L + 1.5, 1.5, 1.0), lens=24.0, resolution=(128, 96))
    lamps = tuple(o.name for o in objects if o.name.endswith("_lamp"))
    return BenchScene(f"interior{rooms}x{cells}", f"{rooms} furnished rooms in a row, camera in the first",
                      objects, cam, excluded=lamps)


def interior(rooms: int, cells: int):
    """The interior as a solver Scene (its bake points: bench_scenes.to_solver or scenes.vertex_points)."""
    from bench_scenes import to_solver

    return to_solver(interior_bench(rooms, cells))[0]


def run_one(rooms, cells, error):
    import resource
    import time

    from bench_scenes import to_solver

    from solver import Settings, bake

    s, pts, _, _ = to_solver(interior_bench(rooms, cells))
    t0 = time.perf_counter()
    r = bake(s, pts, Settings(use_importance=True, error_threshold=error))
    wall = time.perf_counter() - t0
    tot = r.report["totals"]
    return {"rooms": rooms, "cells": cells, "triangles": len(s.triangles), "points": len(pts.positions),
            "seconds": wall, "peak_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
            "elements": tot["elements"], "links": tot["links"], "rays": tot["rays"],
            "embree_share": tot["embree_share"], "estimated_error": tot["estimated_error"],
            "stages": r.report["stages"], "stop": r.report["stop_reason"],
            "first_links": r.report["iterations"][0]["links"]}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--sizes", type=int, nargs="+", default=[1, 2, 4, 8], help="numbers of rooms")
    ap.add_argument("--cells", type=int, default=8)
    ap.add_argument("--error", type=float, default=0.01)
    ap.add_argument("--out", type=Path)
    ap.add_argument("--one", type=int, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.one is not None:
        print(json.dumps(run_one(args.one, args.cells, args.error)))
        return
    rows = []
    for rooms in args.sizes:
        out = subprocess.run([sys.executable, __file__, "--one", str(rooms), "--cells", str(args.cells),
                              "--error", str(args.error)], capture_output=True, text=True, check=True)
        rows.append(json.loads(out.stdout.strip().splitlines()[-1]))
        r = rows[-1]
        print(f"{r['rooms']} rooms: {r['triangles']} triangles, {r['seconds']:.1f} s, {r['peak_mb']:.0f} MB",
              flush=True)
    print("\n| rooms | triangles | bake points | seconds | peak MB | elements | first links | links "
          "| est. error | link / refine / gather s |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        st = r["stages"]
        print(f"| {r['rooms']} | {r['triangles']} | {r['points']} | {r['seconds']:.1f} | {r['peak_mb']:.0f} | "
              f"{r['elements']} | {r['first_links']} | {r['links']} | {r['estimated_error']:.3f} | "
              f"{st.get('link', 0):.1f} / {st.get('refine', 0):.1f} / {st.get('gather', 0):.1f} |")
    if len(rows) >= 2:
        t = np.log([r["triangles"] for r in rows])
        k_time = np.polyfit(t, np.log([r["seconds"] for r in rows]), 1)[0]
        k_mem = np.polyfit(t, np.log([r["peak_mb"] for r in rows]), 1)[0]
        print(f"\nfitted: time ~ triangles^{k_time:.2f}, peak memory ~ triangles^{k_mem:.2f}")
    if args.out:
        args.out.write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
