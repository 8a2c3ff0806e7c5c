"""Points where faces meet at a concave edge (solver/corners.py).

A point beside the edge where a wall meets the ceiling gathers half its light from the wall's
radiosity *at the edge*; read from the wall's element instead, the Cornell box's room edges
baked 11 % RMS off the Cycles reference (+7 % bright), 86 % of its in-view squared error.
"""
from __future__ import annotations

import os

import numpy as np
import pytest

from cornell_solver import cornell_scene
from solver import Settings, bake
from solver.corners import Touch, couple

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
REFERENCE = os.path.join(ROOT, "tests", "data", "cornell_combined_16k.npz")


class _Flat:
    """The two faces of a right angle, as couple() sees them: element 0 (face A, normal +z) and
    element 1 (face B, normal +x), each one leaf."""

    normal = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])
    root = np.array([0, 1])


def test_two_faces_at_an_edge_solve_their_coupled_values():
    """A point p on face A touches face B with visible form factor w (and the reverse for its
    partner q): the coupled values satisfy B_p = pi e_A + rho_A (O_p + w B_q) and the same for q,
    where O is the gathered light less the touching element's share. Exact to 1e-9 (60 Jacobi
    sweeps at a contraction of rho w = 0.45)."""
    rho_a, rho_b, e_a, e_b, w = 0.9, 0.5, 0.0, 0.1, 0.5
    b_elem = np.array([[2.0], [0.0], [0.0], [2.0]])  # patches 2e + side: each face reads 2.0 from the other
    o_p, o_q = 0.3, 0.7  # what each gathers from the rest of the scene
    irr_p = np.array([[o_p + w * 2.0]])
    touches = Touch(np.array([0]), np.array([1]), np.array([1]), np.array([w]), np.array([[0.0, 0.0, 1e-6]]),
                    np.array([[0.0, 0.0, 0.5]]), b_elem[[3]], np.zeros(1))

    def partners(where, inside, element, side):
        assert np.allclose(where, [[0.0, 0.0, 1e-6]])
        back = Touch(np.array([0]), np.array([0]), np.array([0]), np.array([w]), np.array([[1e-6, 0.0, 1e-6]]),
                     np.array([[0.5, 0.0, 0.0]]), b_elem[[0]], np.zeros(1))
        return (np.array([[o_q + w * 2.0]]), np.array([[rho_b]]), np.array([[e_b]]), np.array([[1e-6, 0.0, 1e-6]]),
                np.array([[1.0, 0.0, 0.0]]), back)

    irr = couple(irr_p, np.array([[rho_a]]), np.array([[e_a]]), np.array([[1e-6, 0.0, 0.0]]),
                 np.array([[0.0, 0.0, 1.0]]), touches, _Flat, partners, 1e-4)
    # B_p = rho_a (o_p + w B_q), B_q = pi e_b + rho_b (o_q + w B_p)
    m = np.array([[1.0, -rho_a * w], [-rho_b * w, 1.0]])
    b_p, b_q = np.linalg.solve(m, [rho_a * o_p, np.pi * e_b + rho_b * o_q])
    assert irr[0, 0] == pytest.approx(o_p + w * b_q, rel=1e-9)
    assert b_p == pytest.approx(rho_a * irr[0, 0], rel=1e-9)


def test_a_point_near_an_edge_keeps_its_share_of_the_element_value():
    """The same right angle with p a distance off the edge: its touch of face B keeps a share s of
    what the gather read (2.0) and takes 1 - s from the partner at the edge,
    B_p = rho_A (O_p + w ((1 - s) B_q + s 2.0)). Exact to 1e-9 as above."""
    rho_a, rho_b, e_b, w, share = 0.9, 0.5, 0.1, 0.4, 0.25
    o_p, o_q = 0.3, 0.7
    near = Touch(np.array([0]), np.array([1]), np.array([1]), np.array([w]), np.array([[0.0, 0.0, 1e-6]]),
                 np.array([[0.0, 0.0, 0.5]]), np.array([[2.0]]), np.array([share]))

    def partners(where, inside, element, side):
        back = Touch(np.array([0]), np.array([0]), np.array([0]), np.array([w]), np.array([[1e-6, 0.0, 1e-6]]),
                     np.array([[0.5, 0.0, 0.0]]), np.array([[2.0]]), np.zeros(1))
        return (np.array([[o_q + w * 2.0]]), np.array([[rho_b]]), np.array([[e_b]]), np.array([[1e-6, 0.0, 1e-6]]),
                np.array([[1.0, 0.0, 0.0]]), back)

    irr = couple(np.array([[o_p + w * 2.0]]), np.array([[rho_a]]), np.array([[0.0]]), np.array([[3e-3, 0.0, 0.0]]),
                 np.array([[0.0, 0.0, 1.0]]), near, _Flat, partners, 1e-4)
    m = np.array([[1.0, -rho_a * w * (1 - share)], [-rho_b * w, 1.0]])
    b_p, b_q = np.linalg.solve(m, [rho_a * (o_p + w * share * 2.0), np.pi * e_b + rho_b * o_q])
    assert irr[0, 0] == pytest.approx(o_p + w * ((1 - share) * b_q + share * 2.0), rel=1e-9)
    assert b_p == pytest.approx(rho_a * irr[0, 0], rel=1e-9)


def test_nothing_touches_nothing_changes():
    irr = np.array([[1.0], [2.0]])
    out = couple(irr, np.ones((2, 1)), np.zeros((2, 1)), np.zeros((2, 3)), np.zeros((2, 3)), Touch.join([]),
                 _Flat, None, 1e-4)
    assert out is irr


def _per_reference_vertex(points, values, ref):
    """Mean of the baked corners at each reference vertex (same position, normal within 25 degrees)."""
    d = np.linalg.norm(ref["positions"][:, None, :] - points.positions[None, :, :], axis=2)
    same = (d < 1e-4) & (ref["normals"] @ points.normals.T > 0.9)
    count = same.sum(axis=1)
    out = (same.astype(float) @ values) / np.maximum(count, 1)[:, None]
    out[count == 0] = np.nan
    return out


@pytest.mark.skipif(not os.path.exists(REFERENCE), reason="Cornell reference not made yet")
def test_cornell_room_edges_against_cycles():
    """Vertices on the room's edges (shared by two of the room's objects) against the 16k-spp
    Cycles reference (its noise ~0.2 %): relative RMS within 3 %. Measured at error threshold
    0.04 (0.2 in the 5x larger thresholds of then), importance off: 1.3 % (the walls' other
    vertices 0.16 %), the same at 0.01; before the edges
    were solved together, 11 % (+7 % bias). What is left is not the solution's (it does not move
    with the threshold): the worst vertex is the room's corner by the floor, 4 % bright."""
    scene, points, *_ = cornell_scene(with_camera=False)
    res = bake(scene, points, Settings(use_importance=False, error_threshold=0.04))
    ref = np.load(REFERENCE)
    names = [str(n) for n in ref["object_names"]]
    ours = _per_reference_vertex(points, res.combined, ref)
    truth = ref["combined"]
    pos = ref["positions"]
    room = np.isin(ref["object_index"], [names.index(n) for n in ("floor", "ceiling", "back", "left", "right")])
    obj = ref["object_index"]
    shared = (np.linalg.norm(pos[:, None] - pos[None], axis=2) < 5e-3) & room[None] & (obj[:, None] != obj[None])
    edge = shared.any(axis=1)  # the published walls are not quite square: no bounding-box test
    ok = room & ~np.isnan(ours[:, 0])

    def rel(m):
        return float(np.linalg.norm(ours[m] - truth[m]) / np.linalg.norm(truth[m]))

    assert rel(ok & edge) < 0.03, (rel(ok & edge), rel(ok & ~edge))


def test_a_partner_at_a_gathered_point_reuses_it():
    """A partner placed where a bake point of the same triangle side already is (a wall's own
    corner at a floor's corner) takes that point (exact bookkeeping): within 1e-4 of the diagonal
    on the same triangle and facing the same way, and not otherwise; its touch records are the
    point's, relabelled, once per partner that reuses it."""
    from solver.bake import _same_points

    pos = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    tri = np.array([4, 4, 7])
    up = np.array([0.0, 0.0, 1.0])
    nrm = np.tile(up, (3, 1))
    where = np.array([[2e-5, 0, 0], [1.0, 3e-4, 0], [1.0, 0, 0], [0, 1.0, 1e-5], [0, 1.0, 0], [0, 0, 0]])
    tri_q = np.array([4, 4, 5, 7, 7, 4])
    nrm_q = np.array([up, up, up, up, -up, up])
    same = _same_points(where, tri_q, nrm_q, pos, tri, nrm, diagonal=1.0)
    # near, too far, other triangle, near, other side, exact
    np.testing.assert_array_equal(same, [0, -1, -1, 2, -1, 0])

    z = np.zeros
    t = Touch(np.array([2, 0, 2]), np.array([10, 11, 12]), z(3, np.int64), np.array([0.1, 0.2, 0.3]),
              z((3, 3)), z((3, 3)), z((3, 1)), z(3))
    got = t.of_points(np.array([2, 1, 0, 2]), np.array([5, 6, 7, 8]))
    np.testing.assert_array_equal(got.point, [5, 5, 7, 8, 8])
    np.testing.assert_array_equal(got.element, [10, 12, 11, 10, 12])
    np.testing.assert_allclose(got.weight, [0.1, 0.3, 0.2, 0.1, 0.3])


def test_a_partner_reuses_a_point_of_its_plane_that_its_place_sees():
    """A Blender corner lies on one triangle of its face, so a partner on the floor's other
    triangle at that vertex has no point of its own triangle there: it reuses the floor's point
    when the two sample places see each other, and not across a block's wall standing between
    them (the floor beside the block and under it bake apart), nor facing the other way."""
    from solver.bake import _reusable
    from solver.visibility import RayCaster

    floor = [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]]
    wall = [[0.4, 0.3, 0], [0.4, 0.7, 0], [0.4, 0.7, 0.2], [0.4, 0.3, 0.2]]  # a block's side, x = 0.4
    v = np.array(floor + wall, dtype=np.float64)
    tris = np.array([[0, 1, 2], [0, 2, 3], [4, 5, 6], [4, 6, 7]])
    caster = RayCaster(v, tris, 1)
    up = np.array([0.0, 0.0, 1.0])
    lift = np.array([0.0, 0.0, 1e-4])
    # bake points: the floor's corner at the origin (on triangle 0), a floor point under the
    # block at its wall's foot (triangle 1), and one on triangle 1 at (0.2, 0.6)
    pos = np.array([[0.0, 0.0, 0.0], [0.4, 0.5, 0.0], [0.2, 0.6, 0.0]])
    tri = np.array([0, 1, 1])
    nrm = np.tile(up, (3, 1))
    gathered_at = np.array([[0.004, 0.002, 0], [0.41, 0.5, 0], [0.2, 0.6, 0]]) + lift  # their sample places
    # partners: at the origin on triangle 1 (the same place, the other triangle of the plane);
    # at the wall's foot beside the block (sampled at x = 0.39); at the origin facing down;
    # at (0.2, 0.6) on triangle 1 itself
    where = np.array([[0.0, 0.0, 0.0], [0.4, 0.5, 0.0], [0.0, 0.0, 0.0], [0.2, 0.6, 0.0]])
    tri_q = np.array([1, 0, 1, 1])
    n_q = np.array([up, up, -up, up])
    places = np.array([[0.002, 0.004, 0], [0.39, 0.5, 0], [0.002, 0.004, 0], [0.2, 0.6, 0]]) + lift
    same = _reusable(where, tri_q, n_q, places, pos, tri, nrm, gathered_at, caster)
    caster.close()
    np.testing.assert_array_equal(same, [0, -1, -1, 2])


def test_a_partner_across_a_cells_face_is_found():
    """Places are matched in cells of 10 tol: a partner 2e-6 from a bake point but across a
    cell's face is found all the same (in the cells shifted by half of one)."""
    from solver.bake import _same_points

    up = np.array([[0.0, 0.0, 1.0]])
    pos = np.array([[1e-3 - 1e-6, 0.5, 0.0]])
    where = np.array([[1e-3 + 1e-6, 0.5, 0.0], [1e-3 + 2e-4, 0.5, 0.0]])  # across the face; too far
    same = _same_points(where, np.array([3, 3]), np.repeat(up, 2, 0), pos, np.array([3]), up, diagonal=1.0)
    np.testing.assert_array_equal(same, [0, -1])
