"""Where no camera looks, a ceiling right over a lamp still gets the lamp's light.

The two-rooms benchmark scene hangs a lamp 1 cm under each ceiling; the camera in room A sees
neither ceiling over its lamp. Points no camera sees are not gathered (importance on): they
bake their leaves' values. The ceiling over a lamp gets its light through a slit, and where
importance is low a cluster link's few rays carry it: at one seed of these three (2) they all
missed and the vertex baked 0.01 against Cycles' 19.5. Sides trapped under something are now
gathered though unseen. Tolerance 15 %: a coarse bake (ε 0.04) against a 16k-spp reference, where
the other seeds land within 3 %.
"""
import sys
from pathlib import Path

import numpy as np
import pytest

BENCH = Path(__file__).resolve().parents[1] / "benchmarks"
sys.path.insert(0, str(BENCH))

import bench_reference  # noqa: E402
import bench_scenes  # noqa: E402

from solver import Settings, bake  # noqa: E402


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_unseen_ceiling_over_a_lamp_is_lit(seed):
    bs = bench_scenes.two_rooms()
    pos, nrm, _, keep = bench_scenes.vertex_table(bs)
    view = bench_scenes.visible_vertices(bs)
    ref = bench_reference.load(bs).values
    over_lamp = np.flatnonzero(keep & np.all(np.abs(pos - [6.0, 1.5, 2.5]) < 1e-6, axis=1) & (nrm[:, 2] < -0.9))
    assert len(over_lamp) == 1 and not view[over_lamp[0]], "the test needs the unseen vertex over lamp B"
    scene, points, corner_vertex, n_vertices = bench_scenes.to_solver(bs)
    res = bake(scene, points, Settings(use_importance=True, error_threshold=0.04, seed=seed))
    x = bench_scenes.average_to_vertices(res.combined, corner_vertex, n_vertices)
    i = over_lamp[0]
    assert x[i].mean() == pytest.approx(ref[i].mean(), rel=0.15)
