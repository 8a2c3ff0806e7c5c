"""Solver benchmark: time per stage, elements, links, rays/s vs raw embree throughput.

    python tests/benchmarks/bench_solver.py [--quick]

Prints a markdown table. "Raw" is the two-thread embree occlusion throughput on
the same geometry with the same batch size, measured in the same run; "in
batches" is our rays per second of embree wall time, "overall" rays per second
of the whole bake, "embree share" the fraction of the bake spent in embree.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path[:0] = [str(ROOT), str(ROOT / "tests" / "solver"), str(ROOT / "tests" / "benchmarks")]

from cornell_solver import cornell_scene  # noqa: E402
from scenes import Builder, camera, vertex_points  # noqa: E402

from solver import Settings, bake  # noqa: E402
from solver.visibility import RayCaster  # noqa: E402


def raw_throughput(scene, n=2_000_000, threads=2):
    caster = RayCaster(scene.vertices, scene.triangles, threads)
    rng = np.random.default_rng(0)
    lo, hi = scene.vertices.min(0), scene.vertices.max(0)
    a = lo + rng.random((n, 3)) * (hi - lo)
    b = lo + rng.random((n, 3)) * (hi - lo)
    caster.visible(a[:1000], b[:1000])
    t0 = time.perf_counter()
    caster.visible(a, b)
    seconds = time.perf_counter() - t0
    caster.close()
    return n / seconds


def furnished_room(cells):
    """A closed room with boxes inside, walls cut into cells x cells quads: ~12 cells^2 * 2 triangles."""
    b = Builder().box((0, 0, 0), (4, 3, 2.5), n=cells, rho=(0.7, 0.7, 0.7))
    k = max(1, cells // 4)
    for x, y in ((0.8, 0.7), (2.5, 1.8), (1.5, 2.2)):
        b.box((x, y, 0), (x + 0.6, y + 0.5, 0.8), n=k, rho=(0.5, 0.4, 0.3), inward=False)
    b.grid((1.6, 1.2, 2.49), (0, 0.6, 0), (0.8, 0, 0), n=1, rho=(0, 0, 0), emit=(12.0, 12.0, 12.0))
    return b.scene(detectors=[camera((0.3, 0.3, 1.5), (3.5, 2.5, 0.5), res=(128, 96), lens=24)])


def run(name, scene, points, settings):
    raw = raw_throughput(scene)
    t0 = time.perf_counter()
    r = bake(scene, points, settings)
    wall = time.perf_counter() - t0
    tot, st = r.report["totals"], r.report["stages"]
    return {
        "scene": name, "triangles": len(scene.triangles), "points": len(points.positions), "seconds": wall,
        "link": st.get("link", 0), "refine": st.get("refine", 0), "gather": st.get("gather", 0),
        "elements": tot["elements"], "links": tot["links"], "rays": tot["rays"],
        "raw_mrays": raw / 1e6, "batch_mrays": tot["rays_per_second"] / 1e6,
        "overall_mrays": tot["rays"] / wall / 1e6, "embree_share": tot["embree_share"],
        "est_error": tot["estimated_error"],
    }


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="small scenes only (a smoke run)")
    args = ap.parse_args()
    cases = []
    s, pts, *_ = cornell_scene()
    cases.append(("Cornell box (importance on)", s, pts, Settings(use_importance=True)))
    cases.append(("Cornell box (importance off)", s, pts, Settings(use_importance=False)))
    cells = 6 if args.quick else 12  # ~3.5k triangles (larger interiors: bench_scale.py)
    room = furnished_room(cells)
    cases.append((f"furnished room ({len(room.triangles)} tris)", room, vertex_points(room),
                  Settings(use_importance=True, error_threshold=0.004)))
    if not args.quick:  # the 20k-triangle row: two furnished rooms of bench_scale.py
        from bench_scale import interior

        big = interior(2, 26)
        cases.append((f"two furnished rooms ({len(big.triangles)} tris)", big, vertex_points(big),
                      Settings(use_importance=True, error_threshold=0.01)))
    cols = ["scene", "triangles", "points", "seconds", "link", "refine", "gather", "elements", "links", "rays",
            "raw_mrays", "batch_mrays", "overall_mrays", "embree_share", "est_error"]
    print("| " + " | ".join(cols) + " |")
    print("|" + "---|" * len(cols), flush=True)
    rows = []
    for case in cases:  # each row as soon as it is measured (the 20k-triangle bake takes minutes)
        r = run(*case)
        rows.append(r)
        print("| " + " | ".join(f"{r[c]:.3g}" if isinstance(r[c], float) else str(r[c]) for c in cols) + " |",
              flush=True)
    for r in rows:
        print(f"{r['scene']}: our batches reach {r['batch_mrays'] / r['raw_mrays']:.0%} of raw two-thread embree; "
              f"embree is {r['embree_share']:.0%} of the wall time")


if __name__ == "__main__":
    main()
