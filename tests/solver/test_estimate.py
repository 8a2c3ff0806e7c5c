"""The final error estimate at the bake points (solver/estimate.py)."""
import numpy as np

from scenes import Builder, camera, vertex_points
from solver import Settings, bake
from solver.detector import seen_points
from solver.visibility import RayCaster


def floor_under_lamp(blocker: bool):
    """A 2 x 2 m floor (8 x 8 cells) under a 0.5 m square lamp at 1 m, with or without a small
    plate half-way that shadows part of the floor (partial visibility: shadow rays decide)."""
    b = Builder()
    b.grid((-1, -1, 0), (2, 0, 0), (0, 2, 0), n=8, rho=(0.5, 0.5, 0.5))
    b.grid((-0.25, 0.25, 1), (0.5, 0, 0), (0, -0.5, 0), n=1, rho=(0, 0, 0), emit=(10.0, 10.0, 10.0))
    if blocker:
        b.grid((-0.2, -0.2, 0.5), (0.4, 0, 0), (0, 0.4, 0), n=2, rho=(0.5, 0.5, 0.5))
    return b.scene()


def _vertex_means(values, positions):
    """Mean of the corner values at each position (Blender's POINT domain)."""
    at = np.unique(np.round(positions * 1e7).astype(np.int64), axis=0, return_inverse=True)[1].reshape(-1)
    count = np.bincount(at)
    return np.stack([np.bincount(at, weights=values[:, c]) for c in range(values.shape[1])], 1) / count[:, None]


def test_noise_part_is_zero_without_shadows_and_the_gathers_share_of_the_spread_with_them():
    """Without occlusion the gather is deterministic (exact contour form factors): the noise part
    is 0 to rounding. With a blocker, shadow rays make it random. The noise part is the final
    gather's share of the run-to-run spread (RMS difference between bakes with different seeds
    / sqrt(2)); the hierarchy's own sampling (link visibility, escape rays) adds about as much
    again, which it does not see: measured 2026-12-13, per corner, noise part 0.16 % against a
    spread of 0.36 % (4 seed pairs: 0.34-0.38 %). Bar: between 1/4 and 1 of the spread, so it is
    neither absent nor more than the whole; the same for the means at the vertices, which is the
    noise part the estimate uses. Since the corners of a vertex in a flat face are gathered as
    one point (2026-12-24, test_plain_corners.py), the floor's vertices are one point each here,
    so the means' noise is the points'."""
    s = floor_under_lamp(False)
    pts = vertex_points(s)
    r = bake(s, pts, Settings(use_importance=False, error_threshold=0.01))
    est = r.report["estimate"]
    assert est["noise"] < 1e-9, est
    assert r.report["totals"]["estimated_error"] == est["estimated_error"]

    s = floor_under_lamp(True)
    pts = vertex_points(s)
    floor = pts.positions[:, 2] < 1e-6
    runs = [bake(s, pts, Settings(use_importance=False, error_threshold=0.01, seed=seed)) for seed in range(8)]

    def spread(values):
        return np.mean([np.sqrt(((a - b) ** 2).sum() / (a ** 2).sum()) / np.sqrt(2)
                        for a, b in zip(values[0::2], values[1::2])])

    at_corners = spread([x.lighting[floor] for x in runs])
    at_vertices = spread([_vertex_means(x.lighting[floor], pts.positions[floor]) for x in runs])
    noise_corners = np.mean([x.report["estimate"]["noise_points"] for x in runs])
    noise = np.mean([x.report["estimate"]["noise"] for x in runs])
    print(f"noise part per corner {noise_corners:.4f} (spread {at_corners:.4f}), "
          f"per vertex {noise:.4f} (spread {at_vertices:.4f})")
    assert 0.25 < noise_corners / at_corners < 1.0, (noise_corners, at_corners)
    assert 0.25 < noise / at_vertices < 1.0, (noise, at_vertices)
    assert np.isclose(noise, noise_corners, rtol=1e-9), (noise, noise_corners)


def test_noise_part_is_over_the_points_the_camera_sees():
    """A lamp 1 cm under the ceiling lights the ceiling right over it with its back (Cycles'
    emission is two-sided) 27x as brightly as the rest. That ceiling vertex is baked (its
    triangles show past the lamp's rim and interpolate it) but no camera sees it, and as it held
    most of the squared light at the seen face sides, the noise part over those came out a
    fraction of what it is at the points the camera sees (the benchmarks' two rooms: 0.04 %
    where the gather's own spread there is 0.19 %, and 0.20 % over the seen points). Here the
    seed-to-seed spread the camera sees (which the hierarchy's sampling adds to, with two plates
    casting shadows) is 0.44 %, the noise part over the seen points 0.091 % (over the seen face
    sides: 0.034 %). Bar: above 1/7 of the spread and below all of it."""
    b = Builder()
    b.box((0, 0, 0), (2, 2, 1), n=4, rho=(0.6, 0.6, 0.6))
    b.grid((0.75, 1.25, 0.99), (0.5, 0, 0), (0, -0.5, 0), n=1, rho=(0, 0, 0), emit=(20.0, 20.0, 20.0))
    b.grid((0.4, 0.4, 0.3), (0.4, 0, 0), (0, 0.4, 0), n=2, rho=(0.6, 0.6, 0.6))  # shadows: random visibility
    b.grid((0.4, 0.8, 0.3), (0.4, 0, 0), (0, -0.4, 0), n=2, rho=(0.6, 0.6, 0.6))
    cam = camera((0.15, 0.15, 0.2), (1.4, 1.5, 0.8), res=(64, 64), lens=18.0)
    s = b.scene(detectors=[cam])
    pts = vertex_points(s)
    runs = [bake(s, pts, Settings(use_importance=True, error_threshold=0.01, seed=seed)) for seed in range(8)]
    caster = RayCaster(np.asarray(s.vertices, float), np.asarray(s.triangles))
    seen = seen_points([cam], caster, pts.positions, pts.normals) & (np.abs(pts.positions[:, 2] - 0.99) > 1e-6)
    means = [_vertex_means(x.lighting[seen], pts.positions[seen]) for x in runs]
    spread = np.mean([np.sqrt(((one - other) ** 2).sum() / (one ** 2).sum()) / np.sqrt(2)
                      for one, other in zip(means[0::2], means[1::2])])
    noise = np.mean([x.report["estimate"]["noise"] for x in runs])
    over_lamp = (np.abs(pts.positions - (1, 1, 1)) < 1e-9).all(axis=1)
    value = runs[0].lighting.sum(axis=1)
    print(f"noise part {noise:.5f}, spread seen {spread:.5f}; over the lamp {value[over_lamp].mean():.3g}, "
          f"seen {value[seen].mean():.3g}, seen there {seen[over_lamp].any()}")
    assert not seen[over_lamp].any() and value[over_lamp].mean() > 20 * value[seen].mean()
    assert 1 / 7 < noise / spread < 1.0, (noise, spread)


def test_work_to_threshold_follows_the_rounds_power_law():
    """The estimate falling as work^-1/2: reaching a quarter of the last estimate takes 16 times
    the last round's work; at work^-1/4, 256 times. The rate runs from the larger of the rounds
    before the last, so a noisy round (a small room's 1.2 %, 2.7 %, 0.98 % over 138, 407 and
    1055 links + leaves, which then met 0.4 % in one more round) reads as a fast fall, not a slow
    one. An estimate that rose needs unboundedly much, and one already there nothing more."""
    from solver.estimate import work_to_threshold

    works = [1e5, 4e5, 1.6e6]
    half = [0.04, 0.02, 0.01]
    assert np.isclose(work_to_threshold(half, works, 0.0025), 16.0)
    quarter = [0.04 * (w / 1e5) ** -0.25 for w in works]
    assert np.isclose(work_to_threshold(quarter, works, quarter[-1] / 4), 256.0)
    assert work_to_threshold([0.0118, 0.0267, 0.0098], [138, 407, 1055], 0.004) < 3.0
    assert work_to_threshold([0.01, 0.012, 0.013], works, 0.001) == float("inf")
    assert work_to_threshold(half, works, 0.01) == 1.0
