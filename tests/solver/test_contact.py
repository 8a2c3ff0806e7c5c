"""Cuts along contact outlines (solver/contact.py): where a block stands on a floor."""
import numpy as np

from scenes import BakePoints
from solver import Scene, Settings, bake
from solver.contact import split_contacts
from solver.hierarchy import barycentric

LO, HI, HEIGHT = 0.37, 0.83, 0.4  # the block's footprint [LO, HI]^2 on a 1.2 m floor, off its grid


def block_on_floor(precut=False):
    """A 1.2 m floor (8 x 8 grid, normal up) under an open-bottomed block (4 sides + top,
    normals out). precut: the floor's grid also has lines along the block's outline, so no
    floor quad straddles it (the reference)."""
    lines = np.linspace(0, 1.2, 9)
    if precut:
        lines = np.unique(np.concatenate([lines, [LO, HI]]))
    quads, rho = [], []
    for x0, x1 in zip(lines[:-1], lines[1:]):
        for y0, y1 in zip(lines[:-1], lines[1:]):
            quads.append([(x0, y0, 0), (x1, y0, 0), (x1, y1, 0), (x0, y1, 0)])
            rho.append(0.8)
    a, b, h = LO, HI, HEIGHT
    quads += [[(a, a, 0), (b, a, 0), (b, a, h), (a, a, h)], [(b, a, 0), (b, b, 0), (b, b, h), (b, a, h)],
              [(b, b, 0), (a, b, 0), (a, b, h), (b, b, h)], [(a, b, 0), (a, a, 0), (a, a, h), (a, b, h)],
              [(a, a, h), (b, a, h), (b, b, h), (a, b, h)]]
    rho += [0.5] * 5
    v = np.array(quads, float).reshape(-1, 3)
    loops = np.arange(len(quads)) * 4
    r = np.repeat(np.array(rho)[:, None], 3, 1)
    return Scene.from_polygons(v, loops, np.full(len(quads), 4), np.arange(len(v)), r, np.zeros_like(r),
                               environment=np.ones(3))


def test_floor_is_cut_along_the_block_outline_and_nowhere_else():
    s = block_on_floor()
    v, t = np.asarray(s.vertices), np.asarray(s.triangles)
    tv = v[t]
    eps = 1e-9
    grown = lambda p, d: (p[..., 0] > LO + d) & (p[..., 0] < HI - d) & (p[..., 1] > LO + d) & (p[..., 1] < HI - d)
    shrunk = lambda p, d: (p[..., 0] < LO - d) | (p[..., 0] > HI + d) | (p[..., 1] < LO - d) | (p[..., 1] > HI + d)
    straddles = lambda tri: grown(tri, eps).any(axis=1) & shrunk(tri, eps).any(axis=1)
    # a floor triangle straddles if it has corners on both sides or a footprint corner inside it
    fp = np.array([[LO, LO, 0], [HI, LO, 0], [HI, HI, 0], [LO, HI, 0]])
    holds = np.stack([barycentric(tv, np.broadcast_to(c, (len(tv), 3))).min(axis=1) > eps for c in fp], 1).any(1)
    before = (straddles(tv) | holds) & (tv[:, :, 2] == 0).all(axis=1)
    assert before.sum() >= 8  # the test means something: floor triangles straddle the outline
    cut = split_contacts(v, t, np.ones(len(t), bool))
    pv = cut.vertices[cut.triangles]
    # only the straddling floor triangles are cut, into pieces that do not straddle (cut by all
    # four lines, a piece lies in one cell of the 3 x 3 partition: its corners tell)
    np.testing.assert_array_equal(cut.cut, before)
    assert not straddles(pv).any()
    # the pieces tile their triangle: areas add up, orientation kept, corners on the parent
    area = lambda x: 0.5 * np.linalg.norm(np.cross(x[:, 1] - x[:, 0], x[:, 2] - x[:, 0]), axis=1)
    np.testing.assert_allclose(np.bincount(cut.parent, area(pv), len(t)), area(tv), rtol=1e-12)
    n_in = np.cross(tv[:, 1] - tv[:, 0], tv[:, 2] - tv[:, 0])[cut.parent]
    assert (np.einsum("nc,nc->n", np.cross(pv[:, 1] - pv[:, 0], pv[:, 2] - pv[:, 0]), n_in) > 0).all()
    np.testing.assert_allclose(np.einsum("pkj,pjc->pkc", cut.bary, tv[cut.parent]), pv, atol=1e-12)
    # a point on an input triangle is found in the piece that holds it
    rng = np.random.default_rng(1)
    tri = rng.choice(np.flatnonzero(cut.cut), 500)
    w = rng.dirichlet(np.ones(3), 500)
    p = np.einsum("nk,nkc->nc", w, tv[tri])
    piece = cut.locate(tri, p)
    assert (cut.parent[piece] == tri).all()
    assert (barycentric(pv[piece], p).min(axis=1) > -1e-9).all()


def test_nothing_to_cut():
    """A pre-cut floor (the outline lies on its edges), and a lone closed box: no cuts."""
    s = block_on_floor(precut=True)
    assert split_contacts(np.asarray(s.vertices), np.asarray(s.triangles), np.ones(len(s.triangles), bool)) is None
    from scenes import Builder

    box = Builder().box((0, 0, 0), (1, 2, 3), n=3).scene()
    assert split_contacts(np.asarray(box.vertices), np.asarray(box.triangles),
                          np.ones(len(box.triangles), bool)) is None


def _foot_points(scene):
    """Points along the bottom of the block's four sides and on the floor 5 mm outside them."""
    s = np.linspace(LO + 0.02, HI - 0.02, 7)
    pos, nrm = [], []
    for x, y, n in [(s, np.full(7, LO), (0, -1, 0)), (np.full(7, HI), s, (1, 0, 0)),
                    (s, np.full(7, HI), (0, 1, 0)), (np.full(7, LO), s, (-1, 0, 0))]:
        pos.append(np.column_stack([x, y, np.zeros(7)]))
        nrm.append(np.tile(n, (7, 1)))
    foot = np.concatenate(pos)
    side_n = np.concatenate(nrm).astype(float)
    floor = foot + 0.005 * side_n
    t = np.asarray(scene.vertices)[np.asarray(scene.triangles)]
    fn = np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])
    fn /= np.linalg.norm(fn, axis=1, keepdims=True)

    def owner(points, normals):
        hit = []
        for p, n in zip(points, normals):
            bc = barycentric(t, np.broadcast_to(p, (len(t), 3)))
            on = (bc.min(axis=1) > -1e-9) & (fn @ n > 0.99)
            dist = np.abs(np.einsum("nc,nc->n", t[:, 0] - p, fn))
            hit.append(np.flatnonzero(on & (dist < 1e-9))[0])
        return np.array(hit)

    up = np.tile([0.0, 0.0, 1.0], (len(floor), 1))
    return (BakePoints(foot, side_n, owner(foot, side_n)), BakePoints(floor, up, owner(floor, up)))


def test_light_at_the_foot_of_a_block_as_with_a_precut_floor():
    """Under a uniform sky, the block's sides at the floor bake what they bake when the floor's
    grid already follows the outline: within 3 % per point (measured 1.4-1.7 % over two seeds;
    two seeds of the precut scene differ by 1.6 %). Without the cuts the floor elements
    straddling the outline averaged in the dark under the block: the feet baked 5.4 % darker on
    average, 16.6 % at worst. The floor 5 mm beside the block (noisier: 2.6 % between seeds of
    the precut scene, 3.5-3.8 % against the cut one) within 6 %."""
    values = []
    for precut in (False, True):
        s = block_on_floor(precut)
        foot, floor = _foot_points(s)
        both = BakePoints(np.concatenate([foot.positions, floor.positions]),
                          np.concatenate([foot.normals, floor.normals]),
                          np.concatenate([foot.triangles, floor.triangles]))
        r = bake(s, both, Settings(use_importance=False, error_threshold=0.01))
        values.append(r.lighting[:, 0])
        if not precut:
            assert r.report["contact_cuts"]["triangles"] > 0
    rel = values[0] / values[1] - 1
    print(f"feet: max {np.abs(rel[:28]).max():.4f}, floor beside: max {np.abs(rel[28:]).max():.4f}")
    assert np.abs(rel[:28]).max() < 0.03
    assert np.abs(rel[28:]).max() < 0.06


def test_coincident_faces_are_one_surface():
    """Two coplanar unit quads overlapping by half (the second an emitter): each is cut along the
    other's outline, the pieces of the dim one under the bright one stand down, and the area left
    in the transport is the union's (2 - 0.5 x 0.8 = 1.6) to 1e-12; a point on a piece that stood down bakes on
    the piece over it."""
    quads = np.array([[(0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0)],
                      [(0.5, 0.2, 0), (1.5, 0.2, 0), (1.5, 1.2, 0), (0.5, 1.2, 0)]], float)
    s = Scene.from_polygons(quads.reshape(-1, 3), np.array([0, 4]), np.array([4, 4]), np.arange(8),
                            np.full((2, 3), 0.5), np.array([[0.0] * 3, [1.0] * 3]))
    t = np.asarray(s.triangles)
    cut = split_contacts(np.asarray(s.vertices), t, np.ones(len(t), bool),
                         prefer=np.asarray(s.emission).sum(axis=1))
    pv = cut.vertices[cut.triangles]
    area = 0.5 * np.linalg.norm(np.cross(pv[:, 1] - pv[:, 0], pv[:, 2] - pv[:, 0]), axis=1)
    stays = cut.cover < 0
    np.testing.assert_allclose(area[stays].sum(), 1.6, rtol=1e-12)
    first = np.asarray(s.triangle_face)[cut.parent] == 0
    assert (first[~stays]).all()  # the dim quad stands down under the emitter, never the other way
    p = np.array([[0.75, 0.6, 0.0]])
    on = cut.settle(cut.locate(np.array([0]) if barycentric(pv[[0]], p).min() > 0 else np.array([1]), p), p)
    assert not first[on[0]] and cut.cover[on[0]] < 0


def test_a_lamp_a_fifth_of_a_cell_under_the_ceiling_cuts_it():
    """issue 7's interior: a lamp quad 5 cm under a ceiling of 25 cm cells (triangles of size
    sqrt(area) = 17.7 cm; the cut used to need the gap under 0.2 of that). Uncut, the ceiling elements across the lamp's outline let the light
    trapped between the lamp's top and the ceiling out into the room: the furnished bench scene baked
    +3 % bright everywhere (3.6 % in view against Cycles; 0.3 % cut)."""
    cells = np.linspace(0.0, 2.0, 9)
    quads = [[(x1, y0, 2.5), (x0, y0, 2.5), (x0, y1, 2.5), (x1, y1, 2.5)]  # ceiling, normal down
             for x0, x1 in zip(cells[:-1], cells[1:]) for y0, y1 in zip(cells[:-1], cells[1:])]
    lo, hi = (0.6, 0.7), (1.4, 1.3)
    quads.append([(lo[0], lo[1], 2.45), (lo[0], hi[1], 2.45), (hi[0], hi[1], 2.45), (hi[0], lo[1], 2.45)])
    quads.append([(0, 0, 0), (8, 0, 0), (8, 3, 0), (0, 3, 0)])  # the floor of an 8 x 3 m room: the gap is 0.6 %
    # of the scene's diagonal
    v = np.array(quads, float).reshape(-1, 3)
    t = np.concatenate([np.arange(0, len(v), 4)[:, None] + [0, 1, 2], np.arange(0, len(v), 4)[:, None] + [0, 2, 3]])
    tv = v[t]
    ceiling = (tv[:, :, 2] == 2.5).all(axis=1)
    inside = lambda p: (p[..., 0] > lo[0]) & (p[..., 0] < hi[0]) & (p[..., 1] > lo[1]) & (p[..., 1] < hi[1])
    straddles = ceiling & inside(tv).any(axis=1) & ~inside(tv).all(axis=1)
    assert straddles.sum() >= 8
    cut = split_contacts(v, t, np.ones(len(t), bool))
    assert cut is not None and cut.cut[straddles].all()
