"""The run report's estimated error against the measured error, over seeds (issue 5).

    .venv/bin/python tests/benchmarks/estimate_check.py [--scenes cornell,courtyard]
        [--thresholds 0.04,0.01,0.004] [--seeds 0,1]

Bakes every scene at every threshold, importance on and off, with every seed, and prints one
markdown row per bake: seconds, the measured error (in view with importance, all points
without, noise-corrected as in run.py), the final ``totals.estimated_error`` with its noise and
solution parts, and their ratio; then how many ratios are within 2x. Needs the scenes' cached
references (bench_reference.py); no Cycles run.
"""
from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path[:0] = [os.path.dirname(os.path.dirname(HERE)), HERE]

import bench_reference  # noqa: E402
import bench_scenes  # noqa: E402
from run import metrics  # noqa: E402

from solver import Settings, bake  # noqa: E402


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--scenes", default="cornell,courtyard,two_rooms,white_room")
    ap.add_argument("--thresholds", default="0.04,0.01,0.004")
    ap.add_argument("--seeds", default="0,1")
    args = ap.parse_args(argv)
    thresholds = [float(x) for x in args.thresholds.split(",")]
    seeds = [int(x) for x in args.seeds.split(",")]
    print("| scene | threshold | importance | seed | s | measured | estimated | noise | solution | ratio |")
    print("|---|---|---|---|---|---|---|---|---|---|", flush=True)
    ratios = {True: [], False: []}
    for name in args.scenes.split(","):
        bs = bench_scenes.SCENES[name]()
        _, _, _, keep = bench_scenes.vertex_table(bs)
        view = bench_scenes.visible_vertices(bs) & keep
        ref = bench_reference.load(bs)
        if ref is None:
            raise SystemExit(f"no reference for {name}: run tests/benchmarks/bench_reference.py --scenes {name}")
        scene, pts, corner_vertex, nv = bench_scenes.to_solver(bs)
        for imp in (True, False):
            for eps in thresholds:
                for seed in seeds:
                    t0 = time.perf_counter()
                    res = bake(scene, pts, Settings(use_importance=imp, error_threshold=eps, seed=seed))
                    seconds = time.perf_counter() - t0
                    x = bench_scenes.average_to_vertices(getattr(res, bs.quantity), corner_vertex, nv)
                    m = metrics(x, ref, keep, view)
                    measured = m["err_view"] if imp else m["err_all"]
                    est = res.report["estimate"]
                    ratio = est["estimated_error"] / measured if measured > 0 else float("nan")
                    ratios[imp].append(ratio)
                    print(f"| {name} | {eps:g} | {'on' if imp else 'off'} | {seed} | {seconds:.1f} | "
                          f"{100 * measured:.3f} % | {100 * est['estimated_error']:.3f} % | {100 * est['noise']:.3f} % | "
                          f"{100 * est['solution']:.3f} % | {ratio:.2f} |", flush=True)
    for imp, r in ratios.items():
        r = np.array(r)
        if len(r):
            within = int((np.abs(np.log2(r)) <= 1).sum())
            print(f"\nimportance {'on' if imp else 'off'}: {within} of {len(r)} within 2x, median ratio "
                  f"{np.median(r):.2f} (range {r.min():.2f} - {r.max():.2f})")


if __name__ == "__main__":
    main()
