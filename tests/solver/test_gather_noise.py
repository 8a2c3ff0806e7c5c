"""A bright source that something partly hides is not taken as wholly seen by chance.

On the Cornell box's floor, at its open front edge beside the short block, the block hides part
of the lamp. The gather's first rays to a source (4 random, 3 near its corners) decide whether
it is wholly seen, wholly hidden or split further; at 1 seed in 15 all 7 passed, the lamp
counted as wholly seen, and the vertex came out 35 % bright. Sources holding a large share of
a point's light now get more rays before they count as wholly seen or hidden.
"""
import dataclasses
import sys
from pathlib import Path

import numpy as np

BENCH = Path(__file__).resolve().parents[1] / "benchmarks"
sys.path.insert(0, str(BENCH))

import bench_scenes  # noqa: E402

from solver import BakePoints, Settings, bake  # noqa: E402


def test_a_partly_hidden_lamp_gives_no_outliers():
    bs = bench_scenes.cornell()
    pos, _, obj, _ = bench_scenes.vertex_table(bs)
    floor = [o.name for o in bs.objects].index("floor")
    vertex = int(np.argmin(np.linalg.norm(pos - [-0.069, 0.0, 0.0], axis=1) + 10.0 * (obj != floor)))
    assert np.linalg.norm(pos[vertex] - [-0.069, 0.0, 0.0]) < 1e-3, "the test needs the floor's front-edge vertex"
    scene, points, corner_vertex, _ = bench_scenes.to_solver(bs)
    res = bake(scene, points, Settings(use_importance=True, error_threshold=0.04, seed=0))
    corners = np.flatnonzero(corner_vertex == vertex)
    at = BakePoints(np.asarray(points.positions)[corners], np.asarray(points.normals)[corners],
                    np.asarray(points.triangles)[corners])
    values = []
    for seed in range(40):
        res.solution.settings = dataclasses.replace(res.solution.settings, seed=100 + seed)
        values.append(res.solution.evaluate(at)[0].mean(axis=1))
    values = np.array(values)
    median = np.median(values, axis=0)
    assert np.abs(values / median - 1.0).max() < 0.05
