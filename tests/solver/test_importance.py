"""Importance does its job: a camera in one room of two makes the solver work there."""
import numpy as np
import pytest

from scenes import Builder, camera, centroid_points, look_at
from solver import Camera, Settings, bake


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
    on = bake(s, pts, Settings(use_importance=True, error_threshold=0.004, max_elements=6000))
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

    ref = bake(s, pts, Settings(use_importance=False, error_threshold=0.0002, max_elements=60000)).lighting
    # gather_unseen: the room's points behind the camera are compared too
    err = {imp: np.mean([in_view_error(bake(s, pts, Settings(use_importance=imp, error_threshold=2e-5,
                                                             max_elements=800, seed=seed,
                                                             gather_unseen=True)), ref)
                         for seed in range(4)]) for imp in (True, False)}
    print(f"in-view relative RMS at 800 elements: importance on {err[True]:.4f}, off {err[False]:.4f}")
    assert err[True] <= 1.2 * err[False], err


def _box_under_a_camera(projection):
    """A closed unit box lit from under its ceiling; a camera 0.9 m above the floor's centre
    looks straight down. It sees the floor within +-0.324 m of the centre (PERSP: 36 mm
    sensor, 50 mm lens, at 0.9 m) or +-0.3 m (ORTHO, scale 0.6), and nothing else."""
    b = Builder()
    b.box((0, 0, 0), (1, 1, 1), n=4, rho=(0.6, 0.6, 0.6))
    b.grid((0.4, 0.4, 0.98), (0, 0.2, 0), (0.2, 0, 0), n=1, rho=(0, 0, 0), emit=(20.0, 20.0, 20.0))
    eye = np.array([0.5, 0.5, 0.9])
    cam = Camera(position=eye, rotation=look_at(eye, (0.5, 0.5, 0.0), up=(0, 1, 0)), resolution=(64, 64), lens=50.0)
    half = 0.9 * 18.0 / 50.0
    if projection == "ORTHO":
        cam.projection, cam.ortho_scale, half = "ORTHO", 0.6, 0.3
    return b.scene(detectors=[cam]), half


def _under_footprint(s, half):
    """(T,) bool: triangles overlapping the camera's square footprint on the floor (by 20k
    points each); no triangle may overlap it by less than ten pixels' area (then rays could
    miss it) or by nothing while lying within a pixel of it."""
    rng = np.random.default_rng(1)
    u = rng.random((20000, 2))
    u = np.where(u.sum(axis=1, keepdims=True) > 1, 1 - u, u)
    t = s.vertices[s.triangles]
    x = t[:, None, 0] + u[None, :, :1] * (t[:, None, 1] - t[:, None, 0]) + u[None, :, 1:] * (t[:, None, 2] - t[:, None, 0])
    floor = (np.abs(t[:, :, 2]) < 1e-9).all(axis=1)
    out = np.abs(x[..., :2] - 0.5).max(axis=2) - half  # > 0 outside the footprint
    area = 0.5 * np.linalg.norm(np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]), axis=1)
    pixel = (2 * half / 64) ** 2
    over = floor & (out <= 0).any(axis=1)
    assert (area[over] * (out[over] <= 0).mean(axis=1) > 10 * pixel).all()
    assert (out[floor & ~over].min(axis=1) > np.sqrt(pixel)).all()
    return over


@pytest.mark.parametrize("projection", ["PERSP", "ORTHO"])
def test_the_final_gather_runs_where_a_camera_looks(projection):
    """With importance on, points no camera sees keep their elements' values: gathering there
    changes no detector response. Gathered must be exactly the points on triangles the
    camera's footprint overlaps (geometry, not rays), besides at most the ceiling's right over
    the lamp; the seen points must read what a bake that gathers everywhere reads (same
    hierarchy, other random rays: within 3 %, the gather's noise at a point is ~1 %), and the
    bake must cast fewer rays."""
    s, half = _box_under_a_camera(projection)
    pts = centroid_points(s)
    under = _under_footprint(s, half)[pts.triangles]
    settings = dict(use_importance=True, error_threshold=0.01, max_elements=3000)
    focus = bake(s, pts, Settings(**settings))
    full = bake(s, pts, Settings(gather_unseen=True, **settings))
    skipped = [x["why"] for x in focus.report["skipped"] if "no camera sees" in x["why"]]
    # points on the ceiling right over the lamp (2 cm under it) may be gathered though unseen:
    # the sides its rays find trapped under an emitter (solver.bake._trapped_by_emitters)
    c = s.vertices[s.triangles[pts.triangles]].mean(axis=1)
    over_lamp = (np.abs(c[:, 2] - 1.0) < 1e-9) & (np.abs(c[:, :2] - 0.5).max(axis=1) < 0.25)
    unseen = len(pts.positions) - under.sum()
    assert len(skipped) == 1 and unseen - over_lamp.sum() <= int(skipped[0].split()[0]) <= unseen, skipped
    assert not any("no camera sees" in x["why"] for x in full.report["skipped"])
    rel = np.abs(focus.combined[under] / full.combined[under] - 1)
    print(f"{under.sum()} seen points: max {rel.max():.4f} off the full gather; rays "
          f"{focus.report['totals']['rays']} vs {full.report['totals']['rays']}")
    assert rel.max() < 0.03, rel.max()
    assert focus.report["totals"]["rays"] < full.report["totals"]["rays"]
