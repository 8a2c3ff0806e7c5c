"""Property tests over random small scenes (issue 6): random boxes and planes, reflectance in
[0, 0.999], random emitters, sometimes a camera.

For every scene: baked values are finite and non-negative; the total power the surfaces reflect
(on the solved hierarchy) never exceeds emitted / (1 - rho_max), the issue's bar (physics gives
rho_max / (1 - rho_max); test_stability's test_stiff_enclosure_lit_by_one_patch pins the power
balance of a closed room to 0.1 %); and with a camera the adjoint identity <E, Psi> = <R, B>
holds to 1e-6 (the CG tolerance is 1e-11).

`make test` runs a fixed, derandomised handful of examples (profile "ci"); `make fuzz` runs many
more with fresh randomness (profile "fuzz", HYPOTHESIS_PROFILE=fuzz).
"""
import os

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from scenes import Builder, camera, centroid_points
from solver import Settings, bake

settings.register_profile("ci", max_examples=20, deadline=None, derandomize=True, database=None,
                          suppress_health_check=[HealthCheck.too_slow])
settings.register_profile("fuzz", max_examples=int(os.environ.get("FUZZ_EXAMPLES", "300")), deadline=None,
                          database=None, suppress_health_check=[HealthCheck.too_slow])
PROFILE = os.environ.get("HYPOTHESIS_PROFILE", "ci")

coord = st.floats(0.0, 3.0, allow_nan=False)
size = st.floats(0.05, 2.0, allow_nan=False)
# albedos of real materials: black, or 1e-3 and up (see test_stability's tiny-reflectance test for below)
albedo = st.one_of(st.just(0.0), st.floats(1e-3, 0.999, allow_nan=False))
colour = st.one_of(albedo.map(lambda a: (a, a, a)), st.tuples(albedo, albedo, albedo))
radiance = st.floats(1e-3, 1e3, allow_nan=False)
axis = st.sampled_from([((1, 0, 0), (0, 1, 0)), ((0, 1, 0), (1, 0, 0)), ((1, 0, 0), (0, 0, 1)),
                        ((0, 0, 1), (1, 0, 0)), ((0, 1, 0), (0, 0, 1)), ((0, 0, 1), (0, 1, 0)),
                        ((1, 1, 0), (0, 0, 1)), ((1, 0, 1), (0, 1, -1))])


@st.composite
def scenes(draw):
    """(Scene, rho_max, has_camera): 0-2 boxes (open at will), 0-3 planes, 1-2 emitting quads,
    and at will a closed room around them all."""
    b = Builder()
    rho_max = 0.0
    for _ in range(draw(st.integers(0, 2))):
        lo = np.array([draw(coord) for _ in range(3)])
        hi = lo + np.array([draw(size) for _ in range(3)])
        rho, n = draw(colour), draw(st.integers(1, 2))
        b.box(lo, hi, n=n, rho=rho, inward=draw(st.booleans()))
        if draw(st.booleans()):
            _open_top(b, n)
        rho_max = max(rho_max, max(rho))
    n_planes = draw(st.integers(0, 3))
    n_lamps = draw(st.integers(1, 2))
    for k in range(n_planes + n_lamps):
        lamp = k >= n_planes
        o = np.array([draw(coord) for _ in range(3)])
        (u, v) = draw(axis)
        su, sv = draw(size), draw(size)
        rho = (0.0, 0.0, 0.0) if lamp and draw(st.booleans()) else draw(colour)
        e = (draw(radiance),) * 3 if lamp else (0.0, 0.0, 0.0)
        b.grid(o, np.array(u, float) / np.linalg.norm(u) * su, np.array(v, float) / np.linalg.norm(v) * sv,
               n=draw(st.integers(1, 2)), rho=rho, emit=e)
        rho_max = max(rho_max, max(rho))
    if draw(st.booleans()):  # a closed room around everything: the power bound is then nearly tight
        rho = draw(colour)
        b.box((-0.5,) * 3, (5.5,) * 3, n=draw(st.integers(1, 2)), rho=rho)
        rho_max = max(rho_max, max(rho))
    cam = None
    if draw(st.booleans()):
        cam = camera([draw(st.floats(-2.0, 5.0)) for _ in range(3)], (1.5, 1.5, 1.5), res=(16, 16))
    return b.scene(detectors=[cam] if cam is not None else []), rho_max, cam is not None


def _open_top(b: Builder, n):
    """Drop the top (the second of six faces) of the box just added, so light can leave it."""
    b.faces.pop(-5)
    cut = len(b.rho) - 5 * n * n
    del b.rho[cut:cut + n * n], b.emit[cut:cut + n * n]


def reflected_and_emitted(r):
    """(reflected, emitted) power summed over both sides of every leaf of the solved hierarchy, W."""
    sol = r.solution
    t = sol.transport
    kept = np.flatnonzero(sol.to_kept >= 0)
    emit = sol.emit_all[kept][sol.hierarchy.root[t.leaves]][:, :sol.channels]
    emitted = np.pi * np.repeat(emit, 2, axis=0) * t.area_leaf[:, None]
    total = sol.b * t.area_leaf[:, None]
    return (total - emitted).sum(axis=0), emitted.sum(axis=0)


@settings(settings.get_profile(PROFILE))
@given(scenes(), st.booleans(), st.integers(0, 3))
def test_random_scenes(case, importance, seed):
    scene, rho_max, has_camera = case
    pts = centroid_points(scene)
    r = bake(scene, pts, Settings(use_importance=importance and has_camera, error_threshold=0.02,
                                  max_elements=3000, seed=seed))
    assert np.all(np.isfinite(r.combined)) and np.all(np.isfinite(r.lighting))
    assert r.combined.min() >= 0 and r.lighting.min() >= 0
    reflected, emitted = reflected_and_emitted(r)
    assert np.all(reflected >= -1e-9 * emitted)
    assert np.all(reflected <= emitted / (1 - rho_max) * (1 + 1e-9)), (reflected, emitted, rho_max)
    if importance and has_camera and r.report["importance"]:
        d = r.report["detector_response"]
        assert d["relative_difference"] < 1e-6, d
