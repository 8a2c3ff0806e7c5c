"""Furnace, adjoint identity, occlusion, error falling with the threshold."""
import time

import numpy as np
import pytest

from scenes import Builder, camera, centroid_points, vertex_points
from solver import BakePoints, SceneError, Settings, bake
from solver.formfactor import point_polygon


@pytest.mark.parametrize("rho", [0.5, 0.9, 0.99, 0.999])
def test_furnace(rho, record_property):
    """Closed box, uniform E and rho: B = E / (1 - rho) within 0.1 % (issue 2 and 6)."""
    s = Builder().box((0, 0, 0), (1, 1, 1), n=2, rho=(rho,) * 3, emit=(1.0, 1.0, 1.0)).scene()
    t0 = time.perf_counter()
    r = bake(s, vertex_points(s), Settings(use_importance=False))
    seconds = time.perf_counter() - t0
    expected = 1.0 / (1.0 - rho)  # outgoing radiance L = B / pi with E = pi * 1
    assert np.all(np.isfinite(r.combined))
    assert np.abs(r.combined / expected - 1).max() < 1e-3
    it = r.report["iterations"][-1]["cg_iterations"]
    record_property("furnace", f"rho={rho}: CG iterations {it}, {seconds:.2f} s")
    print(f"furnace rho={rho}: CG iterations {it}, {seconds:.2f} s")


def test_reflectance_above_one_is_clamped_with_a_warning():
    s = Builder().box((0, 0, 0), (1, 1, 1), n=1, rho=(1.2, 1.0, 0.5), emit=(1.0, 1.0, 1.0)).scene()
    events = []
    r = bake(s, centroid_points(s), Settings(use_importance=False), on_event=events.append)
    assert any(e.kind == "WARN" and "clamped" in e.message for e in events)
    assert np.all(np.isfinite(r.combined)) and r.combined.max() <= 1 / (1 - 0.999) * 1.001


def test_adjoint_identity():
    """<E, Psi> = <R, B> on one hierarchy to 1e-6 relative (CG tolerance 1e-11)."""
    b = Builder().box((0, 0, 0), (2, 1, 1), n=3, rho=(0.7, 0.5, 0.3))
    b.grid((0.8, 0.3, 0.99), (0.4, 0, 0), (0, 0.4, 0), n=1, rho=(0, 0, 0), emit=(5.0, 5.0, 5.0))
    s = b.scene(detectors=[camera((0.2, 0.2, 0.5), (2, 1, 0.3), res=(48, 48))])
    r = bake(s, centroid_points(s), Settings(error_threshold=0.01))
    d = r.report["detector_response"]
    assert d["R_B"] > 0
    assert d["relative_difference"] < 1e-6
    for it in r.report["iterations"]:
        assert abs(it["response_rb"] - it["response_epsi"]) <= 1e-6 * it["response_rb"]


def test_blocker_hides_half_the_emitter():
    """An opaque square under half of an emitter: irradiance below it is the exact form factor
    to the part of the emitter the blocker's edge leaves visible from each point (the edge
    projects to x = px + (0.5 - px) / 0.9 on the emitter), within 2 % (shadow-ray stratification)."""
    b = Builder()
    b.grid((0, 0, 1.0), (0, 1, 0), (1, 0, 0), n=1, rho=(0, 0, 0), emit=(1.0, 1.0, 1.0))  # faces down
    b.grid((0, 0, 0.9), (0.5, 0, 0), (0, 1, 0), n=1, rho=(0, 0, 0))  # blocker under the x < 0.5 half
    b.grid((-2, -2, 0), (4, 0, 0), (0, 4, 0), n=4, rho=(0.0, 0.0, 0.0))
    s = b.scene()
    pts = np.array([[0.25, 0.5, 0.0], [0.4, 0.3, 0.0]])
    tri = np.full(2, len(s.triangles) - 1)
    r = bake(s, BakePoints(pts, np.tile([0, 0, 1.0], (2, 1)), tri), Settings(use_importance=False))
    edge = pts[:, 0] + (0.5 - pts[:, 0]) / 0.9
    seen = np.stack([np.stack([[e, 0, 1.0], [1, 0, 1.0], [1, 1, 1.0], [e, 1, 1.0]]) for e in edge])
    f = point_polygon(pts, np.tile([0, 0, 1.0], (2, 1)), seen)
    np.testing.assert_allclose(r.lighting[:, 0], f, rtol=0.02)


def test_error_falls_with_the_threshold():
    """A box (rho = 0.9) lit by a lamp under its ceiling: the baked values' error against a fine
    bake (eps 0.0006, 40k elements), averaged over three seeds, falls as epsilon falls. Measured
    2026-12-18 15:25 UTC (AVX2 EPYC, the reference now filling its budget: 39 998 elements
    where the old count of a round's splits stopped it at 33 046): 0.220 % at 0.1, 0.160 % at
    0.02, 0.090 % at 0.01 in the thresholds of then, 5x today's 0.02 / 0.004 / 0.002 (0.206,
    0.145, 0.085 % before); one seed alone does not order them (earlier, seed 1: 0.106, 0.073,
    0.084 %). Bars: the middle bake at most 0.75 of the coarse
    one's error, and the finest not above the middle one by more than 5 % (the noise)."""
    b = Builder().box((0, 0, 0), (1, 1, 1), n=3, rho=(0.9, 0.9, 0.9))
    b.grid((0.3, 0.3, 0.999), (0, 0.4, 0), (0.4, 0, 0), n=1, rho=(0, 0, 0), emit=(10.0, 10.0, 10.0))
    s = b.scene()
    pts = centroid_points(s)
    ref = bake(s, pts, Settings(use_importance=False, error_threshold=0.0006, max_elements=40000)).combined

    def error(eps, seed):
        c = bake(s, pts, Settings(use_importance=False, error_threshold=eps, seed=seed)).combined
        return np.sqrt(np.mean((c - ref) ** 2)) / np.sqrt(np.mean(ref ** 2))

    errs = [np.mean([error(eps, seed) for seed in range(3)]) for eps in (0.02, 0.004, 0.002)]
    print("mean errors", errs)
    assert errs[1] <= 0.75 * errs[0], errs
    assert errs[2] <= 1.05 * errs[1], errs


def test_nothing_emits_is_a_clear_error():
    s = Builder().box((0, 0, 0), (1, 1, 1)).scene()
    with pytest.raises(SceneError, match="nothing emits light"):
        bake(s, centroid_points(s))


@pytest.mark.parametrize("bad", [dict(error_threshold=-1), dict(max_elements=-1), dict(time_limit=-2)])
def test_invalid_settings_fail_before_any_work(bad):
    s = Builder().box((0, 0, 0), (1, 1, 1), emit=(1, 1, 1)).scene()
    with pytest.raises(SceneError):
        bake(s, centroid_points(s), Settings(**bad))


def test_evaluate_more_points_on_the_solved_scene():
    """Points gathered after the bake (texels, refined-mesh vertices) see the same solution:
    the bake's own points gathered again agree within 3 % per point (a fresh shadow-ray seed;
    partly hidden sources are sampled with a few stratified rays) and 0.3 % on average."""
    b = Builder().box((0, 0, 0), (1, 1, 1), n=3, rho=(0.6, 0.5, 0.4))
    b.grid((0.4, 0.4, 0.8), (0, 0.2, 0), (0.2, 0, 0), emit=(5.0, 5.0, 5.0), rho=(0, 0, 0))
    s = b.scene()
    pts = centroid_points(s)
    r = bake(s, pts, Settings(use_importance=False, error_threshold=0.01))
    comb, lit = r.evaluate(pts)
    lit_ok = r.lighting[:, 0] > 1e-3 * r.lighting[:, 0].max()
    np.testing.assert_allclose(lit[lit_ok], r.lighting[lit_ok], rtol=0.03)
    np.testing.assert_allclose(comb[lit_ok], r.combined[lit_ok], rtol=0.03)
    assert abs(lit.sum() / r.lighting.sum() - 1) < 3e-3
