"""solver.lightmap: the adaptive quadratic interpolant behind texture bakes (plain Python, no bpy).

The gather is replaced by closed-form fields here, so each test isolates one property: exact
reproduction of quadratics, few nodes on smooth fields, a jump kept within a texel or two,
and the noise-free shadow test that drives refinement at shadow boundaries.
"""
import importlib.util
import os

import numpy as np

from solver import BakePoints, Scene, lightmap
from solver.visibility import RayCaster

_spec = importlib.util.spec_from_file_location(
    "texels", os.path.join(os.path.dirname(__file__), "..", "..", "operators", "texels.py"))
texels = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(texels)  # pure numpy; the operators package itself needs bpy


def square(size_texels, n=2):
    """A unit square in z = 0 as 2 n^2 triangles, UV = (x, y); (corners, uv, surface)."""
    t = np.linspace(0, 1, n + 1)
    X, Y = np.meshgrid(t, t, indexing="xy")
    v = np.stack([X.ravel(), Y.ravel(), np.zeros(X.size)], axis=1)
    faces = []
    for j in range(n):
        for i in range(n):
            a = j * (n + 1) + i
            faces += [(a, a + 1, a + n + 2), (a, a + n + 2, a + n + 1)]
    f = np.array(faces)
    corners = v[f]
    uv = corners[:, :, :2]
    normals = np.tile([0.0, 0.0, 1.0], (len(f), 3, 1))
    return corners, uv, lightmap.Surface(corners, normals, np.arange(len(f)),
                                         lightmap.triangle_texels(uv) * size_texels), f


def field(fn):
    calls = []

    def gather(p: BakePoints):
        calls.append(len(p.positions))
        return np.repeat(fn(p.positions)[:, None], 3, axis=1)

    return gather, calls


def texel_centres(uv, f, size):
    tri, bary, pix = texels.rasterize(uv, size, size)
    return tri, bary, pix


def test_quadratic_fields_are_reproduced_exactly_with_few_nodes():
    quad = lambda p: 1.0 + 0.5 * p[:, 0] - 0.3 * p[:, 1] + 0.8 * p[:, 0] * p[:, 1] + 0.4 * p[:, 0] ** 2
    size = 256
    corners, uv, surf, f = square(size)
    gather, calls = field(quad)
    interp = lightmap.build(surf, gather, tolerance=0.05)
    tri, bary, _ = texel_centres(uv, f, size)
    pts = np.einsum("nk,nkc->nc", bary, corners[tri])
    got = interp.lookup(tri, bary)[:, 0]
    np.testing.assert_allclose(got, quad(pts), rtol=1e-9)
    # every node gathered once (shared across sub-triangles and triangles), far fewer than texels
    assert sum(calls) == interp.stats["nodes"] < 0.03 * size * size


def test_a_jump_stays_within_two_texels_and_does_not_ring():
    size = 128
    line = 0.37  # a step across the square, not on any sub-triangle edge
    step = lambda p: np.where(p[:, 0] + 0.3 * p[:, 1] < line + 0.15, 0.2, 1.0)
    corners, uv, surf, f = square(size)
    interp = lightmap.build(surf, field(step)[0], tolerance=0.05)
    tri, bary, _ = texel_centres(uv, f, size)
    pts = np.einsum("nk,nkc->nc", bary, corners[tri])
    got = interp.lookup(tri, bary)[:, 0]
    assert got.min() >= 0.2 - 1e-12 and got.max() <= 1.0 + 1e-12  # no overshoot
    dist_texels = np.abs(pts[:, 0] + 0.3 * pts[:, 1] - line - 0.15) / np.hypot(1, 0.3) * size
    wrong = np.abs(got - step(pts)) > 0.01
    assert dist_texels[wrong].max() <= lightmap.VALUE_FINEST + 1.0
    assert interp.stats["unresolved"] > 0  # the leaves on the line are read piecewise linearly


def test_contact_lines_are_refined_even_where_nodes_sit_on_them():
    """A jump along x = 9/16 that is half-way exactly on the line (a lamp 1 mm under a ceiling:
    the ceiling above the lamp's edge sees half the lamp). The first mesh (corners 1/8 apart)
    has the midpoints of the edges across the line on it, so each such midpoint holds the mean
    of its edge's ends and the midpoint test is blind (texels 8 from the line stay wrong).
    Given as a contact line, it is refined to the finest size: no texel more than a texel and
    a half from it is wrong."""
    size = 128
    x0 = 9 / 16
    step = lambda p: np.where(np.abs(p[:, 0] - x0) < 1e-9, 0.6, np.where(p[:, 0] < x0, 1.0, 0.2))
    corners, uv, surf, f = square(size, n=1)
    tri, bary, _ = texel_centres(uv, f, size)
    pts = np.einsum("nk,nkc->nc", bary, corners[tri])
    dist_texels = np.abs(pts[:, 0] - x0) * size
    lines = lightmap.CutLines(surf, [0, 1], [[x0, 0.0, 0.0]] * 2, [[x0, 1.0, 0.0]] * 2)
    worst = {}
    for name, cl in (("blind", None), ("lines", lines)):
        got = lightmap.build(surf, field(step)[0], tolerance=0.05, cut_lines=cl).lookup(tri, bary)[:, 0]
        wrong = np.abs(got - step(pts)) > 0.01
        worst[name] = dist_texels[wrong].max(initial=0.0)
    assert worst["blind"] > 4, worst
    assert worst["lines"] <= lightmap.FINEST + 1.0, worst


def test_leaves_on_a_contact_line_read_their_own_side():
    """Points within a texel of a contact line where an outline touches the face (a block on a
    floor; the line 0.3 texel off the node grid): the finest leaves it crosses are read from
    their nodes on the point's side, so the step stays sharp; the piecewise-linear reading
    spread it over the leaf (measured: 24 % of such points off by > 1 %, up to 0.29 texel from
    the line)."""
    from solver.hierarchy import barycentric
    size = 128
    x0 = 9 / 16 + 0.3 / size
    step = lambda p: np.where(p[:, 0] < x0, 1.0, 0.2)
    corners, uv, surf, f = square(size, n=1)
    lines = lightmap.CutLines(surf, [0, 1], [[x0, 0.0, 0.0]] * 2, [[x0, 1.0, 0.0]] * 2)
    rng = np.random.default_rng(0)
    y = rng.uniform(0.05, 0.95, 4000)
    off = (rng.random(4000) - 0.5) * 2 / size
    p = np.stack([x0 + off, y, np.zeros_like(y)], 1)
    t = np.zeros(len(p), dtype=np.int64)
    t[barycentric(corners[t], p).min(axis=1) < -1e-12] = 1
    interp = lightmap.build(surf, field(step)[0], tolerance=0.05, cut_lines=lines)
    assert interp.stats["on_contact_lines"] > 0
    bc = barycentric(corners[t], p)
    err = np.abs(interp.lookup(t, bc)[:, 0] - step(p))
    assert err.max() < 1e-9, (np.abs(off) * size)[err > 1e-9].max()
    # an outline 1 cm off the face (a lamp hanging under a ceiling: the jump is a ramp about that
    # wide, more than a tenth of these 8 mm leaves) is read piecewise linearly, as before
    soft = lightmap.CutLines(surf, [0, 1], [[x0, 0.0, 0.0]] * 2, [[x0, 1.0, 0.0]] * 2, height=[0.01] * 2)
    interp = lightmap.build(surf, field(step)[0], tolerance=0.05, cut_lines=soft)
    got = interp.lookup(t, bc)
    interp.on_line = None
    np.testing.assert_array_equal(got, interp.lookup(t, bc))


def test_segment_touch_test():
    tri = np.array([[[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]]] * 4)
    s0 = np.array([[0.2, 0.2], [2.0, 2.0], [-1.0, 0.5], [0.6, 0.6]])
    s1 = np.array([[0.3, 0.1], [3.0, 2.0], [2.0, 0.5], [1.0, 1.0]])
    # inside; far away; crossing without an end inside; beyond the hypotenuse by 0.14 (size 1.41)
    np.testing.assert_array_equal(lightmap._segment_touches(tri, s0, s1, tol=0.05), [True, False, True, False])
    assert lightmap._segment_touches(tri[3:], s0[3:], s1[3:], tol=0.25)[0]


def test_shadow_share_is_exact_and_drives_refinement_to_the_shadow_edge():
    """A unit square emitter at z = 2 over a floor, a small occluder at z = 1: the visible share is
    0 in the umbra, 1 far out, and the sub-triangles crossing the penumbra's edges are split."""
    emitter = np.array([[-0.5, -0.5, 2.0], [0.5, -0.5, 2.0], [0.5, 0.5, 2.0], [-0.5, 0.5, 2.0]])
    occ = np.array([[-0.3, -0.3, 1.0], [0.3, -0.3, 1.0], [0.3, 0.3, 1.0], [-0.3, 0.3, 1.0]])
    floor = np.array([[-2, -2, 0.0], [2, -2, 0.0], [2, 2, 0.0], [-2, 2, 0.0]])
    v = np.concatenate([floor, occ, emitter])
    quads = np.array([[0, 1, 2, 3], [4, 5, 6, 7], [8, 11, 10, 9]])
    tris = np.concatenate([quads[:, [0, 1, 2]], quads[:, [0, 2, 3]]])
    emit = np.zeros((len(tris), 3))
    emit[[2, 5]] = 1.0
    scene = Scene(v, tris, np.full((len(tris), 3), 0.5), emit)
    caster = RayCaster(v, tris)
    try:
        ep = lightmap.emitter_points(scene)
        assert 16 <= len(ep[0]) <= lightmap.EMITTER_POINTS
        pts = BakePoints(np.array([[0.0, 0.0, 0.0], [1.9, 1.9, 0.0]]), np.tile([0, 0, 1.0], (2, 1)), np.array([0, 0]))
        share = lightmap.visible_share(pts, ep, caster)
        np.testing.assert_array_equal(share, [0.0, 1.0])
        # the floor triangles only, with a field that knows nothing of the shadow
        corners = v[tris[[0, 3]]]
        surf = lightmap.Surface(corners, np.tile([0, 0, 1.0], (2, 3, 1)), np.array([0, 3]), np.full(2, 4 * 256.0))
        interp = lightmap.build(surf, field(lambda p: np.ones(len(p)))[0], scene, caster, coarse=16)
    finally:
        caster.close()
    assert interp.stats["max_level"] >= 8  # down to about half a texel at the penumbra's edges
    # only along the shadow's edges: far fewer leaves than a uniform mesh at that depth
    assert interp.stats["leaves"] < 0.05 * 2 * 4 ** interp.stats["max_level"]


def test_texels_by_an_edge_average_their_share_of_the_footprint():
    """A sharp edge (1 above a slanted line, 0 below) through a 32^2 texture: every texel holds the
    share of its footprint (the central half texel, as in Cycles) above the line, measured on
    64 x 64 points. Tolerance 0.03 (measured 0.007 with the texels by the edge on 8 x 8 samples;
    nine samples alone give 0.06). Slivers of 1-15 % of a footprint must not read 0 (nine
    samples miss them: the outer ones sit a twelfth of a texel inside the footprint)."""
    size = 32
    corners, uv, _, f = square(size, n=1)
    tri, bary, pix = texel_centres(uv, f, size)

    def values(t, b):
        p = np.einsum("nk,nkc->nc", b, corners[t])
        return np.repeat((p[:, 1] > 0.3 + 0.37 * p[:, 0]).astype(float)[:, None], 3, axis=1)

    rgb, n_edge = texels.box_filter(values, tri, bary, pix, (size, size), texels.bary_gradients(uv, size, size),
                                    uv, texels.uv_neighbours(uv, f), samples=3)
    y, x = np.divmod(pix, size)
    g = ((np.arange(64) + 0.5) / 64 - 0.5) * texels.FOOTPRINT
    px = (x[:, None, None] + 0.5 + g[None, None, :]) / size
    py = (y[:, None, None] + 0.5 + g[None, :, None]) / size
    exact = (py > 0.3 + 0.37 * px).mean(axis=(1, 2))
    err = np.abs(rgb[:, 0] - exact)
    sliver = (exact > 0.01) & (exact < 0.15)
    print(f"edge texels {n_edge}, max error {err.max():.3f}, slivers {sliver.sum()}, smallest {rgb[sliver, 0].min():.3f}")
    assert err.max() < 0.03
    assert sliver.any() and (rgb[sliver, 0] > 0).all()
    assert n_edge < 4 * size  # only texels by the line are resampled
