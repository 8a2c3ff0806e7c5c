"""The corners of a vertex in a flat face, with nothing else near, are gathered as one point.

A bake point per triangle corner puts 3.4 corners at each vertex of the Cornell box's flat
walls (6 in a grid's interior), and they gathered the same light 1e-5 of the scene apart. Merged,
the vertex is one gather with the corners' shadow rays and light samples together: the traversal
and its form factors, most of a gather's time, are done once. Where another surface comes near
(a block's foot, a room's edge) the corners stay apart, as Cycles bakes them."""
import numpy as np

from scenes import Builder, vertex_points
from solver import Settings, bake
from solver.cluster import build_clusters, faces_near
from solver.gather import gather_irradiance
from solver.hierarchy import Hierarchy
from solver.visibility import RayCaster


def _quad(a, b, c, d):
    return [[a, b, c], [a, c, d]]


def _floor_and_block():
    """A unit floor at z = 0 and a closed block [0.4, 0.6]^2 x [0, 0.2] standing on it."""
    tris = _quad((0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0))
    lo, hi = np.array([0.4, 0.4, 0.0]), np.array([0.6, 0.6, 0.2])
    c = [lo + (hi - lo) * np.array([i & 1, (i >> 1) & 1, (i >> 2) & 1]) for i in range(8)]
    for f in ((0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)):
        tris += _quad(*(c[k] for k in f))
    return np.array(tris, dtype=np.float64)


def test_only_points_that_another_surface_touches_count_as_near():
    h = Hierarchy(_floor_and_block())
    cl = build_clusters(h)
    up = [0.0, 0.0, 1.0]
    points = np.array([[0.1, 0.1, 0.0],  # the floor, far from the block
                       [0.4, 0.4, 0.0],  # the block's corner on the floor
                       [0.5, 0.4, 0.0],  # the foot of a side face
                       [0.39, 0.5, 0.0],  # a centimetre off the block
                       [0.5, 0.5, 0.2],  # the middle of the block's top (its own plane)
                       [0.4, 0.5, 0.2]])  # the top's edge, where a side face meets it
    normals = np.array([up] * len(points))
    near = faces_near(points, normals, h, cl, 1e-4, 1e-9)
    assert near.tolist() == [False, True, True, False, False, True]
    assert faces_near(points[3:4], normals[3:4], h, cl, 0.02, 1e-9).tolist() == [True]


def test_a_point_standing_for_several_casts_their_rays():
    # a floor point in the penumbra of a plate that hides part of a lamp above it
    tris = np.array(_quad((-2, -2, 0), (2, -2, 0), (2, 2, 0), (-2, 2, 0))
                    + _quad((-0.25, -0.25, 1), (0.25, -0.25, 1), (0.25, 0.25, 1), (-0.25, 0.25, 1))
                    + _quad((0.0, -1, 0.5), (1, -1, 0.5), (1, 1, 0.5), (0.0, 1, 0.5)), dtype=np.float64)
    h = Hierarchy(tris)
    caster = RayCaster(tris.reshape(-1, 3), np.arange(3 * len(tris)).reshape(-1, 3))
    b_node = np.zeros((2 * len(h), 1))
    b_node[2 * 2:2 * 4] = 1.0  # the lamp, both sides
    point, normal = np.array([[0.01, 0.0, 1e-6]]), np.array([[0.0, 0.0, 1.0]])

    def gathered(seed, times):
        return gather_irradiance(point, normal, h, b_node, caster, np.random.default_rng(seed), times=times)[0, 0]

    assert all(gathered(s, None) == gathered(s, np.ones(1, np.int64)) for s in range(5))
    once = np.array([gathered(s, None) for s in range(200)])
    four = np.array([gathered(s, np.array([4])) for s in range(200)])
    assert once.std() > 0, "the point must be in the penumbra"
    assert abs(four.mean() / once.mean() - 1) < 0.05
    assert 0.3 < four.std() / once.std() < 0.7  # 1/2 for four times the rays


def test_corners_beside_a_block_and_under_it_stay_apart():
    """A room's floor (8 x 8 cells of 0.25 m) with a block standing on four of them: at a vertex
    on the block's foot the floor's corners under the block and beside it bake apart; in the
    open floor the corners of a vertex are one point and bake alike."""
    b = Builder()
    b.box((0, 0, 0), (2, 2, 2), n=8, rho=(0.5, 0.5, 0.5))
    b.grid((0.75, 1.25, 1.99), (0.5, 0, 0), (0, -0.5, 0), rho=(0, 0, 0), emit=(20.0, 20.0, 20.0))
    b.box((0.5, 0.5, 0), (1.0, 1.0, 0.5), rho=(0.5, 0.5, 0.5), inward=False)
    s = b.scene()
    pts = vertex_points(s)
    r = bake(s, pts, Settings(use_importance=False, error_threshold=0.04))
    merged = r.report["gather_points"]
    assert 0 < merged["merged_points"] < merged["bake_points"], merged
    pos, nrm, light = np.asarray(pts.positions), np.asarray(pts.normals), r.lighting.mean(axis=1)
    floor = (np.abs(pos[:, 2]) < 1e-9) & (nrm[:, 2] > 0.5)

    def corners_at(x, y):
        at = np.flatnonzero(floor & (np.linalg.norm(pos[:, :2] - [x, y], axis=1) < 1e-9))
        assert len(at) >= 2, (x, y)
        return light[at]

    foot = corners_at(0.5, 0.75)
    assert foot.max() > 2 * foot.min() + 1e-6, foot  # under the block it is dark
    for x, y in ((1.5, 1.5), (0.25, 1.75), (1.75, 0.25), (1.25, 0.5)):
        c = corners_at(x, y)
        assert c.max() > 0 and np.ptp(c) == 0.0, (x, y, c)
