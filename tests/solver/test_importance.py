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


def test_in_view_error_with_importance_at_equal_elements():
    """At a small element budget (800: ~580 elements) the camera's room bakes as close to a fine
    view-independent bake with importance on as off, not closer: the final gather re-does the
    first bounce at every point, so with either hierarchy the room sits at the gather's own
    ~0.8 % (relative RMS; budgets of 450, 600 and 1000 give the same, as does a box of coarser
    input faces). Measured 2026-12-18 (AVX2 EPYC), seeds 0-3: on 0.83/0.82/0.81/0.79 %, off
    0.80/0.71/0.81/0.85 % (means 0.81 vs 0.79 %); over the face sides camera rays hit, seeds 0-5:
    0.95 vs 1.04 %. (Before close pairs got 16-point quadrature in solver/linking.py both were
    ~1.4 %, too dark from the lamps 2 cm under the ceilings, and on came out lower by chance.)
    So the issue's "lower at equal elements" is not shown here; importance earns its keep in
    work (test above: elements go to the seen room). Bar: on within 1.2x of off (mean of four
    seeds; seed to seed the two differ by up to 20 %)."""
    s = two_rooms()
    pts = centroid_points(s)
    seen = pts.positions[:, 0] < 0.999

    def in_view_error(res, ref):
        return np.sqrt(np.mean((res.lighting[seen] - ref[seen]) ** 2)) / np.sqrt(np.mean(ref[seen] ** 2))

    ref = bake(s, pts, Settings(use_importance=False, error_threshold=1e-3, max_elements=60000)).lighting
    err = {imp: np.mean([in_view_error(bake(s, pts, Settings(use_importance=imp, error_threshold=1e-4,
                                                             max_elements=800, seed=seed)), ref)
                         for seed in range(4)]) for imp in (True, False)}
    print(f"in-view relative RMS at 800 elements: importance on {err[True]:.4f}, off {err[False]:.4f}")
    assert err[True] <= 1.2 * err[False], err
