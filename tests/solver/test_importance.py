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
    """At a small element budget (800: ~650 elements) the camera's room bakes closer to a fine
    view-independent bake with importance on than off: mean relative RMS over three seeds
    2.02 % vs 2.16 % (measured 2026-12-13; per seed 1.82/2.19/2.04 vs 2.15/2.25/2.10; 1.39 % vs
    1.58 % before hidden cluster links kept an error in solver/linking.py, which changed the
    reference as well). With larger budgets both reach the final gather's own ~1 %, so the gain
    shows only where elements are scarce."""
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
