"""The level of a stiff scene's solution, round by round, and what the closure leaves open.

    python tests/benchmarks/stiff_level.py [--scene white_room] [--errors 0.01 0.002] [--unsure-limit 1.414]

In a closed room of reflectance 0.97 a light-absorption error d moves every value by about
rho d / (1 - rho), 32 d, so the room's level is where a stiff bake goes wrong first. For each
error threshold this bakes the scene once and prints, per closure (one per refinement round, after
the coarse solve's), the reflecting leaf patches whose form factors still miss their goal
(1 - escape) by more than 1e-4 after the closure's scaling: how many, their share of the area,
their area-mean ratio to the goal, the worst, and where the worst are. Then the bake's total flux
(sum of area x radiosity over leaf patches, in the solver's frame) and the in-view mean ratio to
the scene's Cycles reference. Wraps solver.bake's `close` to look; changes nothing it computes
unless --unsure-limit is given (solver.closure.UNSURE_LIMIT). No Blender needed.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path[:0] = [str(ROOT), str(ROOT / "tests" / "benchmarks")]

import bench_reference  # noqa: E402
import bench_scenes  # noqa: E402

import solver.closure as closure  # noqa: E402
from solver import Settings, bake  # noqa: E402

bake_module = sys.modules["solver.bake"]
OPEN = 1e-4  # a row is open when its sum misses its goal by more than this share


def watched_close(show: int):
    """solver.bake's close, printing the rows it leaves open (the caller's frame has h, leaves, rho)."""
    def close(t, escape, *args, **kwargs):
        out = closure.close(t, escape, *args, **kwargs)
        caller = sys._getframe(1).f_locals
        h, leaves, rho = caller["h"], caller["leaves"], caller["rho"][:, 0]
        goal = np.clip(1.0 - escape, 0.0, 1.0)
        ratio = np.where(goal > 0, t.push_apply(np.ones(t.n)) / np.maximum(goal, 1e-300), 1.0)
        area = t.area_leaf
        reflecting = rho > 0
        open_rows = reflecting & (np.abs(ratio - 1.0) > OPEN)
        mean_open = (area * ratio)[open_rows].sum() / max(area[open_rows].sum(), 1e-300)
        print(f"  closure on {t.n} leaf patches: {int(open_rows.sum())} reflecting rows open, "
              f"{area[open_rows].sum() / area[reflecting].sum():.2%} of the area, area-mean ratio "
              f"{mean_open:.4f} (worst {ratio[open_rows].min(initial=1.0):.4f}); all reflecting rows "
              f"{(area * ratio)[reflecting].sum() / area[reflecting].sum():.6f}", flush=True)
        centre = np.repeat(h.tri[leaves].mean(axis=1), 2, axis=0)
        for i in np.flatnonzero(open_rows)[np.argsort(ratio[open_rows])][:show]:
            print(f"    patch {i} (side {i % 2}) at {np.round(centre[i], 3)} (frame units): ratio {ratio[i]:.4f}, "
                  f"goal {goal[i]:.3f}, scaling {out[1][i]:.3f}, unsure scaling {out[0][i]:.3f}", flush=True)
        return out
    return close


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scene", default="white_room", choices=sorted(bench_scenes.SCENES))
    ap.add_argument("--errors", type=float, nargs="+", default=[0.01, 0.002])
    ap.add_argument("--unsure-limit", type=float, help="solver.closure.UNSURE_LIMIT for this run")
    ap.add_argument("--show", type=int, default=3, help="open rows to list per closure, worst first")
    args = ap.parse_args(argv)
    if args.unsure_limit is not None:
        closure.UNSURE_LIMIT = args.unsure_limit
    bake_module.close = watched_close(args.show)
    bs = bench_scenes.SCENES[args.scene]()
    _, _, _, keep = bench_scenes.vertex_table(bs)
    view = bench_scenes.visible_vertices(bs) & keep
    ref = bench_reference.load(bs).values.mean(axis=1)
    scene, points, corner_vertex, n_vertices = bench_scenes.to_solver(bs)
    for eps in args.errors:
        print(f"{args.scene} at error threshold {eps:g}:", flush=True)
        res = bake(scene, points, Settings(use_importance=True, error_threshold=eps))
        s = res.solution
        flux = float((s.hierarchy.area[s.hierarchy.leaves()][:, None] * s.b[:, 0].reshape(-1, 2)).sum())
        x = bench_scenes.average_to_vertices(getattr(res, bs.quantity), corner_vertex, n_vertices).mean(axis=1)
        rep = res.report
        print(f"  {len(rep['iterations'])} rounds, {rep['totals']['elements']} elements: total flux {flux:.4f}, "
              f"in view ours / reference {np.mean(x[view] / ref[view]):.4f}, estimate "
              f"{rep['totals']['estimated_error']:.3%}, stop: {rep['stop_reason']}", flush=True)


if __name__ == "__main__":
    main()
