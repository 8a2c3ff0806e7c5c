"""The solver alone on the Cornell box against the stored 16k-spp Cycles reference.

    python tests/benchmarks/cornell_error.py [--error 0.004] [--importance]

Bakes every face corner (tests/solver/cornell_solver.py), averages the corners of each reference
vertex that share its position and face orientation (the reference meshes have separate vertices
per face), and prints the relative RMS over all vertices but the lamp's, per-object RMS and bias,
the per-round series and the time per stage. No Blender needed.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path[:0] = [str(ROOT), str(ROOT / "tests" / "solver")]

from cornell_solver import cornell_scene  # noqa: E402

from solver import Settings, bake  # noqa: E402

REFERENCE = ROOT / "tests" / "data" / "cornell_combined_16k.npz"


def per_reference_vertex(points, values, ref):
    """Mean of the baked corners at each reference vertex (same position, normal within 25 degrees)."""
    out = np.full(ref["combined"].shape, np.nan)
    for q, (p, n) in enumerate(zip(ref["positions"], ref["normals"])):
        near = np.flatnonzero(np.linalg.norm(points.positions - p, axis=1) < 1e-4)
        same = near[points.normals[near] @ n > 0.9]
        if len(same):
            out[q] = values[same].mean(axis=0)
    return out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--error", type=float, default=0.004)
    ap.add_argument("--importance", action="store_true")
    ap.add_argument("--save", help="write the per-vertex values (ours, reference, positions) to this .npz")
    args = ap.parse_args()
    scene, points, *_ = cornell_scene()
    t0 = time.perf_counter()
    r = bake(scene, points, Settings(use_importance=args.importance, error_threshold=args.error))
    seconds = time.perf_counter() - t0
    ref = np.load(REFERENCE)
    names = list(ref["object_names"])
    ours = per_reference_vertex(points, r.combined, ref)
    truth = ref["combined"]
    keep = np.array([names[o] != "light" for o in ref["object_index"]]) & ~np.isnan(ours[:, 0])
    rel = np.sqrt(((ours - truth)[keep] ** 2).sum() / (truth[keep] ** 2).sum())
    if args.save:
        np.savez(args.save, ours=ours, truth=truth, keep=keep, positions=ref["positions"],
                 normals=ref["normals"], object_index=ref["object_index"], object_names=ref["object_names"])
    tot = r.report["totals"]
    print(f"error {args.error}, importance {args.importance}: {seconds:.1f} s, relative RMS {100 * rel:.2f} % "
          f"over {keep.sum()} vertices; {tot['elements']} elements, {tot['links']} links, "
          f"embree {100 * tot['embree_share']:.0f} % of the time; stop: {r.report['stop_reason']}")
    for k, name in enumerate(names):
        m = (ref["object_index"] == k) & keep
        if m.any():
            d = ours[m] - truth[m]
            print(f"  {name}: rms {100 * np.sqrt((d ** 2).sum() / (truth[m] ** 2).sum()):.2f} %, "
                  f"bias {100 * d.sum() / truth[m].sum():+.2f} %")
    print("rounds (elements, links, estimated error):",
          [(it["elements"], it["links"], round(it["estimated_error"], 4)) for it in r.report["iterations"]])
    print("stages (s):", {k: round(v, 1) for k, v in r.report["stages"].items()})


if __name__ == "__main__":
    main()
