"""Scaling benchmark (issue 7): bake time and peak memory against triangle count.

    python tests/benchmarks/bench_scale.py [--sizes 2 4 8] [--cells 6] [--error 0.05] [--out CSV]

A generated interior: a row of rooms (4 x 3 x 2.5 m) joined by doorways, each with a
lamp under its ceiling and three subdivided boxes; the camera stands in the first
room looking through the door. Every size runs in its own process, so the peak
resident memory (ru_maxrss) is that bake's alone. Prints a markdown table and the
fitted exponent of time ~ triangles^k. True error at these sizes needs a Cycles
reference per size, which this script does not make: it reports the bake's own
estimate.
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path[:0] = [str(ROOT), str(ROOT / "tests" / "solver")]

ROOM = np.array([4.0, 3.0, 2.5])
DOOR = (1.1, 0.9, 2.0)  # y from, width, height


def interior(rooms: int, cells: int):
    """Scene of `rooms` rooms along x; walls cut into cells x cells quads per room face."""
    from scenes import Builder, camera

    b = Builder()
    L, W, H = ROOM
    k = max(1, cells // 3)
    for r in range(rooms):
        x0 = r * L
        b.grid((x0, 0, 0), (0, W, 0), (L, 0, 0), n=cells, rho=(0.7, 0.7, 0.7))  # floor, up
        b.grid((x0, 0, H), (L, 0, 0), (0, W, 0), n=cells, rho=(0.8, 0.8, 0.8))  # ceiling, down
        b.grid((x0, 0, 0), (L, 0, 0), (0, 0, H), n=cells, rho=(0.6, 0.5, 0.4))  # y = 0 wall, +y
        b.grid((x0, W, 0), (0, 0, H), (L, 0, 0), n=cells, rho=(0.4, 0.5, 0.6))  # y = W wall, -y
        if r == 0:
            b.grid((0, 0, 0), (0, 0, H), (0, W, 0), n=cells, rho=(0.6, 0.6, 0.6))  # x = 0 end wall
        # the wall at the room's far end: solid for the last room, else a doorway
        xe = x0 + L
        y0, dw, dh = DOOR
        if r == rooms - 1:
            b.grid((xe, 0, 0), (0, W, 0), (0, 0, H), n=cells, rho=(0.6, 0.6, 0.6))
        else:
            for face_x, flip in ((xe, False), (xe, True)):  # both sides face their room
                parts = [((0, 0), (y0, H)), ((y0 + dw, 0), (W - y0 - dw, H)), ((y0, dh), (dw, H - dh))]
                for (py, pz), (sy, sz) in parts:
                    u, v = np.array([0, sy, 0.0]), np.array([0, 0, sz])
                    o = (face_x, py, pz)
                    if flip:
                        b.grid(o, v, u, n=max(1, cells // 2), rho=(0.6, 0.6, 0.6))
                    else:
                        b.grid(o, u, v, n=max(1, cells // 2), rho=(0.6, 0.6, 0.6))
        b.grid((x0 + 1.6, 1.2, H - 0.05), (0, 0.6, 0), (0.8, 0, 0), rho=(0, 0, 0), emit=(12.0, 12.0, 12.0))
        for (bx, by, sx, sy, sz) in ((0.6, 0.4, 0.8, 0.5, 0.8), (2.4, 1.9, 0.9, 0.7, 0.5), (1.4, 2.1, 0.5, 0.5, 1.2)):
            b.box((x0 + bx, by, 0), (x0 + bx + sx, by + sy, sz), n=k, rho=(0.5, 0.4, 0.3), inward=False)
    cam = camera((0.4, 0.4, 1.6), (L + 1.5, 1.5, 1.0), res=(128, 96), lens=24)
    return b.scene(detectors=[cam])


def run_one(rooms, cells, error):
    import resource
    import time

    from scenes import vertex_points

    from solver import Settings, bake

    s = interior(rooms, cells)
    pts = vertex_points(s)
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
    ap.add_argument("--error", type=float, default=0.05)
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
