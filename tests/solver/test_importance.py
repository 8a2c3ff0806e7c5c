"""Importance does its job: a camera in one room of two makes the solver work there."""
import numpy as np

from scenes import Builder, camera, centroid_points
from solver import Settings, bake


def two_rooms():
    """Rooms x in [0,1] (seen) and [1,2] (unseen), joined by a door in the wall x = 1;
    each has a light under its ceiling."""
    b = Builder()
    b.box((0, 0, 0), (2, 1, 1), n=4, rho=(0.6, 0.6, 0.6))
    # the dividing wall at x = 1 from 4 x 4 cells, two-sided, with a 2-cell door at the bottom middle
    cells = 4
    for iy in range(cells):
        for iz in range(cells):
            if iy in (1, 2) and iz in (0, 1):
                continue
            b.grid((1.0, iy / cells, iz / cells), (0, 1 / cells, 0), (0, 0, 1 / cells), n=1, rho=(0.6, 0.6, 0.6))
    for x0 in (0.4, 1.4):
        b.grid((x0, 0.4, 0.98), (0, 0.2, 0), (0.2, 0, 0), n=1, rho=(0, 0, 0), emit=(20.0, 20.0, 20.0))
    cam = camera((0.1, 0.1, 0.5), (0.6, 0.9, 0.4), res=(64, 64), lens=20.0)
    return b.scene(detectors=[cam])


def test_elements_concentrate_in_the_seen_room():
    s = two_rooms()
    pts = centroid_points(s)
    on = bake(s, pts, Settings(use_importance=True, error_threshold=0.02, max_elements=6000))
    h = on.hierarchy
    leaves = h.leaves()
    x = on.solution.frame.to_world(h.centroid[leaves])[:, 0]
    seen, unseen = (x < 0.999).sum(), (x > 1.001).sum()
    assert seen > 1.5 * unseen, (seen, unseen)
    assert on.report["importance"] is True
    assert on.report["detector_response"]["relative_difference"] < 1e-6


def test_in_view_error_is_lower_with_importance_at_equal_elements():
    """At a small element budget (800: ~580 elements) the camera's room bakes closer to a fine
    view-independent bake with importance on than off: mean relative RMS over three seeds
    1.15 % vs 1.59 % (measured 2026-12-18 on an AVX2 EPYC; per seed 0.96/1.44/1.06 vs
    1.66/1.34/1.76; seeds 0-5: 1.26 % vs 1.46 %; on the machine of 2026-12-13 2.02 % vs 2.16 %).
    The gain is small and seed to seed it can reverse: over the triangles camera rays hit (which
    include some of the far room through the door) seeds 0-5 give 1.50 % on vs 1.35 % off. Both
    bakes are ~1 % too dark there, from the lamps 2 cm under the ceilings (at 800 elements floor
    and walls absorb 1-2 % less than a photon trace of the scene says, the reference bake 0.2 %
    less; with the lamps at z = 0.8 both sit at ~0.5 % and equal). With larger budgets both
    reach the final gather's own floor, so the gain shows only where elements are scarce."""
    s = two_rooms()
    pts = centroid_points(s)
    seen = pts.positions[:, 0] < 0.999

    def in_view_error(res, ref):
        return np.sqrt(np.mean((res.lighting[seen] - ref[seen]) ** 2)) / np.sqrt(np.mean(ref[seen] ** 2))

    ref = bake(s, pts, Settings(use_importance=False, error_threshold=1e-3, max_elements=60000)).lighting
    err = {imp: np.mean([in_view_error(bake(s, pts, Settings(use_importance=imp, error_threshold=1e-4,
                                                             max_elements=800, seed=seed)), ref)
                         for seed in range(3)]) for imp in (True, False)}
    print(f"in-view relative RMS at 800 elements: importance on {err[True]:.4f}, off {err[False]:.4f}")
    assert err[True] < err[False]
