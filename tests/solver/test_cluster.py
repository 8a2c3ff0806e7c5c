"""Clusters above the input triangles: tree bounds, exact coverage by the first links, and
agreement of clustered and unclustered bakes."""
import importlib

import numpy as np
import pytest

import solver.cluster as cluster
from scenes import Builder, camera, centroid_points
from solver import Settings, bake
from solver.cluster import build_clusters, patch_groups
from solver.hierarchy import Hierarchy
from solver.linking import Relevance, initial_links
from solver.visibility import RayCaster

bake_module = importlib.import_module("solver.bake")


def furnished_box():
    b = Builder().box((0, 0, 0), (2, 2, 1.5), n=4, rho=(0.6, 0.6, 0.6))
    b.box((0.4, 0.5, 0), (0.9, 1.1, 0.6), n=2, rho=(0.5, 0.4, 0.3), inward=False)
    b.grid((0.8, 0.8, 1.49), (0, 0.4, 0), (0.4, 0, 0), rho=(0, 0, 0), emit=(8.0, 8.0, 8.0))
    return b.scene()


def _setup(scene):
    h = Hierarchy(scene.vertices[scene.triangles])
    caster = RayCaster(scene.vertices, scene.triangles, 2)
    return h, caster


def test_tree_bounds_hold():
    """Every patch is in exactly one leaf position and in all its ancestors; a cluster's
    sphere holds its members' vertices and its children's members (exact, up to 1e-12)."""
    s = furnished_box()
    h, caster = _setup(s)
    cl = build_clusters(h, patch_groups(h, caster, np.random.default_rng(0)))
    n_patches = 2 * h.n_roots
    assert np.array_equal(np.sort(cl.order), np.arange(n_patches))  # each patch once in the order
    # children partition their parent's members
    for c in range(len(cl)):
        members = set(cl.order[cl.lo[c]:cl.hi[c]])
        kids = set()
        for k in (cl.child_a[c], cl.child_b[c]):
            kids |= set(cl.order[cl.lo[-1 - k]:cl.hi[-1 - k]]) if k < 0 else {k}
        assert kids == members
        corners = h.tri[np.array(sorted(members)) // 2].reshape(-1, 3)
        assert np.linalg.norm(corners - cl.centre[c], axis=1).max() <= cl.radius[c] * (1 + 1e-12)
    # the top ends cover every patch once
    top = []
    for k in cl.top:
        top += list(cl.order[cl.lo[-1 - k]:cl.hi[-1 - k]]) if k < 0 else [k]
    assert sorted(top) == list(range(n_patches))
    caster.close()


def _member_patches(cl, e, s):
    if e < 0:
        return cl.order[cl.lo[-1 - e]:cl.hi[-1 - e]]
    return np.array([2 * e + s])


@pytest.mark.parametrize("admissible, loose", [(0.5, None), (0.9, None), (0.5, "half"), (0.5, "all")])
def test_first_links_cover_every_pair_once(admissible, loose, monkeypatch):
    """Each pair of patches that can exchange light (facing, not coplanar) is stood for by
    exactly one link -- never twice (double light) and never missing (lost light) -- also
    where a relevance bound lets pairs stay as they are (half the patches relevant, or none)."""
    monkeypatch.setattr(cluster, "ADMISSIBLE", admissible)
    b = Builder().box((0, 0, 0), (1, 1, 1), n=2)
    b.box((0.3, 0.3, 0), (0.6, 0.6, 0.4), n=1, inward=False)
    s = b.scene()
    h, caster = _setup(s)
    cl = build_clusters(h, patch_groups(h, caster, np.random.default_rng(1)))
    relevance = None
    if loose:
        weight = np.ones(2 * h.n_roots) if loose == "half" else np.zeros(2 * h.n_roots)
        weight[h.centroid[np.arange(2 * h.n_roots) // 2, 0] < 0.5] = 0.0
        relevance = Relevance.of_patches(cl, weight, np.ones(2 * h.n_roots), 1e-12)
    links, _ = initial_links(h, cl, caster, np.random.default_rng(2), relevance=relevance)
    if loose:
        assert relevance.loose_links > 0
    n_p = 2 * h.n_roots
    count = np.zeros((n_p, n_p), dtype=int)
    for i, si, j, sj in zip(links.i, links.si, links.j, links.sj):
        pa, pb = _member_patches(cl, i, si), _member_patches(cl, j, sj)
        count[np.ix_(pa, pb)] += 1
        count[np.ix_(pb, pa)] += 1
    assert count.max() == 1, "a patch pair is linked twice"
    # every patch pair whose fronts face each other across open space must be linked
    c = h.centroid
    nrm = h.normal
    p = np.arange(n_p)
    pn = nrm[p // 2] * (1 - 2 * (p % 2))[:, None]
    d = c[p // 2][None] - c[p // 2][:, None]
    facing = (np.einsum("abc,ac->ab", d, pn) > 1e-9) & (np.einsum("abc,bc->ab", -d, pn) > 1e-9)
    # only pairs that see each other at their centres (no blocker in between)
    a_idx, b_idx = np.nonzero(np.triu(facing, 1))
    seen = caster.visible(c[a_idx // 2], c[b_idx // 2], pn[a_idx], pn[b_idx])
    missing = (count[a_idx, b_idx] == 0) & seen
    assert missing.sum() == 0, f"{missing.sum()} facing, mutually visible patch pairs have no link"
    caster.close()


def test_clustered_and_unclustered_bakes_agree(monkeypatch):
    """The same room with clusters and with links between input triangles only
    (ADMISSIBLE = 0): values agree within the sum of their error thresholds (2 x 5 %)
    in relative RMS, and the clustered bake starts from fewer links."""
    s = furnished_box()
    pts = centroid_points(s)
    settings = Settings(use_importance=False, error_threshold=0.01)
    clustered = bake(s, pts, settings)
    monkeypatch.setattr(cluster, "ADMISSIBLE", 0.0)
    plain = bake(s, pts, settings)
    a, b = clustered.combined, plain.combined
    rel = np.sqrt(((a - b) ** 2).sum() / (b ** 2).sum())
    assert rel < 0.10, rel
    first_c = clustered.report["iterations"][0]["links"]
    first_p = plain.report["iterations"][0]["links"]
    assert first_c < 0.75 * first_p, (first_c, first_p)


def test_first_links_stay_coarse_where_no_camera_looks(monkeypatch):
    """Two sealed furnished rooms, a camera in one: the other's importance is exactly 0, so its
    cluster pairs are linked as they are, not split down to triangles where partly hidden or
    close. The first links must be fewer by a quarter than without the coarse solve's bound, and
    the seen room must bake the same within the sum of the two bakes' thresholds (2 x 5 %,
    relative RMS: each bake's error is below its threshold, here ~1 %)."""
    b = Builder()
    for x0 in (0.0, 3.0):
        b.box((x0, 0, 0), (x0 + 2, 2, 1.5), n=4, rho=(0.6, 0.6, 0.6))
        b.box((x0 + 0.4, 0.5, 0), (x0 + 0.9, 1.1, 0.6), n=2, rho=(0.5, 0.4, 0.3), inward=False)
        b.grid((x0 + 0.8, 0.8, 1.49), (0, 0.4, 0), (0.4, 0, 0), rho=(0, 0, 0), emit=(8.0, 8.0, 8.0))
    s = b.scene(detectors=[camera((0.1, 0.1, 1.2), (1.5, 1.5, 0.3), res=(48, 48), lens=18.0)])
    pts = centroid_points(s)
    settings = Settings(use_importance=True, error_threshold=0.01, gather_unseen=True)
    coarse = bake(s, pts, settings)
    monkeypatch.setattr(bake_module, "_relevance", lambda *a, **k: None)
    split = bake(s, pts, settings)
    first_c, first_s = (r.report["link_budget"]["first_links"] for r in (coarse, split))
    assert coarse.report["link_budget"]["loose_links"] > 0
    assert any(x["what"] == "splitting" for x in coarse.report["skipped"])
    assert first_c < 0.75 * first_s, (first_c, first_s)
    seen = pts.positions[:, 0] < 2.0
    a, c = coarse.combined[seen], split.combined[seen]
    rel = np.sqrt(((a - c) ** 2).sum() / (c ** 2).sum())
    print(f"first links {first_c} with the bound, {first_s} without; seen room differs by {rel:.4f}")
    assert rel < 0.10, rel


def test_spaces_that_cannot_see_each_other_get_their_own_groups():
    """Two closed rooms side by side and a closed solid on the first one's floor: each room's
    inside is one group, the solid's outside shares its room's group (but for its bottom, which
    lies on the floor and sees through it), and the rooms differ (a cluster mixing them would
    spread light through the walls between them)."""
    b = Builder()
    b.box((0, 0, 0), (1, 1, 1), n=2)
    b.box((1.5, 0, 0), (2.5, 1, 1), n=2)
    b.box((0.3, 0.3, 0), (0.6, 0.6, 0.4), n=1, inward=False)
    s = b.scene()
    h, caster = _setup(s)
    groups = patch_groups(h, caster, np.random.default_rng(0))
    caster.close()
    room_a, room_b, solid = np.arange(0, 48), np.arange(48, 96), np.arange(96, 108)  # triangles
    solid = solid[s.vertices[s.triangles[solid]][:, :, 2].max(axis=1) > 1e-9]  # not the bottom
    front = lambda t: groups[2 * t]  # noqa: E731 - inward rooms and the outward solid face in
    assert len(np.unique(front(room_a))) == 1 and len(np.unique(front(room_b))) == 1
    assert front(room_a)[0] != front(room_b)[0]
    assert np.all(front(solid) == front(room_a)[0])


def test_components_of_a_graph():
    """Connected components by hooking and pointer jumping: two chains and a lone node."""
    u = np.array([0, 1, 2, 5, 6])
    v = np.array([1, 2, 3, 6, 4])
    label = cluster._components(8, u, v)
    np.testing.assert_array_equal(label, [0, 0, 0, 0, 4, 4, 4, 7])


def test_the_slit_over_a_lamp_under_a_ceiling_is_kept_apart():
    """A lamp 1 cm under a ceiling lights the patch right above it, and the light is trapped
    between the two: that patch's rays nearly all hit the lamp's back. A few rays graze out
    through the slit, and on some seeds they used to join it to the room's group. Clusters
    then mixed the hot patch with the rest of the ceiling and let its light out: the white
    room bench scene came out +11.7 % in view at seeds 1 and 2, 1.3 % at seed 0. Such a patch
    now gets a group apart from the rest of its space, on every seed (checked over ten; the
    code before failed at seed 0), and the rest of the ceiling stays one group."""
    b = Builder().box((0, 0, 0), (2, 2, 1.5), n=5, rho=(0.97, 0.97, 0.97))
    b.grid((0.8, 0.8, 1.49), (0, 0.4, 0), (0.4, 0, 0), rho=(0, 0, 0), emit=(8.0, 8.0, 8.0))
    s = b.scene()
    h, caster = _setup(s)
    c = h.centroid
    ceiling = np.flatnonzero(np.abs(c[:h.n_roots, 2] - 1.5) < 1e-9)
    over = (np.abs(c[ceiling, 0] - 1.0) < 0.2) & (np.abs(c[ceiling, 1] - 1.0) < 0.2)
    spot, rest = ceiling[over], ceiling[~over]
    assert len(spot) == 2 and len(rest) == 48
    for seed in range(10):
        groups = patch_groups(h, caster, np.random.default_rng(seed))
        front = groups[2 * spot]
        assert not np.isin(front, groups[2 * rest]).any(), seed
        assert len(np.unique(groups[2 * rest])) == 1, seed
    caster.close()


def test_cluster_throughput_is_second_order_accurate():
    """A small lamp over a floor: the summed throughput of the lamp's element to the floor
    clusters near the admissibility limit ((R_a + R_b) / r in [0.3, 0.5]) against the exact one
    (Lambert's contour to every member triangle, 64 stratified points on the lamp). The
    centre-point formula misses it by the kernel's curvature over the ends: by more than 0.5 %
    here, or the test would mean nothing; the sigma-point formula must land within 0.15 % (it is
    exact to second order; the rest is fourth order and the 64-point quadrature)."""
    from solver.cluster import approximate, end_geometry, second_order_throughput
    from solver.formfactor import point_polygon
    from solver.hierarchy import sample_triangles

    b = Builder().grid((0, 0, 0), (2, 0, 0), (0, 2, 0), n=16)
    b.grid((0.85, 0.85, 0.6), (0, 0.3, 0), (0.3, 0, 0), rho=(0, 0, 0), emit=(1.0, 1.0, 1.0))
    s = b.scene()
    h, caster = _setup(s)
    caster.close()
    cl = build_clusters(h, None)
    lamp = np.flatnonzero(h.centroid[:h.n_roots, 2] > 0.5)[0]  # one lamp triangle, facing down (side 0)
    c = np.arange(len(cl))
    floor_up = np.array([np.all(cl.order[cl.lo[k]:cl.hi[k]] % 2 == 0) and
                         np.all(h.centroid[cl.order[cl.lo[k]:cl.hi[k]] // 2, 2] < 0.1) for k in c])
    c = c[floor_up]
    i = np.full(len(c), lamp)
    si = np.zeros(len(c), np.int8)
    j, sj = -1 - c, np.zeros(len(c), np.int8)
    ca, ra, *_ = end_geometry(h, cl, i, si)
    cb, rb, *_ = end_geometry(h, cl, j, sj)
    ratio = (ra + rb) / np.linalg.norm(cb - ca, axis=1)
    near = (ratio > 0.3) & (ratio < 0.5)
    assert near.sum() >= 10
    i, si, j, sj, c = i[near], si[near], j[near], sj[near], c[near]
    centre = approximate(h, cl, i, si, j, sj)[0]
    second = second_order_throughput(h, cl, i, si, j, sj)
    pts = sample_triangles(h.tri[[lamp]], 64, np.random.default_rng(0))[0]  # stratified
    down = -h.normal[lamp] if h.normal[lamp][2] > 0 else h.normal[lamp]
    exact = np.zeros(len(c))
    for n, k in enumerate(c):
        tri = h.tri[cl.order[cl.lo[k]:cl.hi[k]] // 2]
        f = point_polygon(np.repeat(pts, len(tri), 0), np.tile(down, (len(pts) * len(tri), 1)), np.tile(tri, (len(pts), 1, 1)))
        exact[n] = h.area[lamp] * f.mean() * len(tri)
    print(f"centre {centre.sum() / exact.sum() - 1:+.4f}, second order {second.sum() / exact.sum() - 1:+.5f}")
    assert abs(centre.sum() / exact.sum() - 1) > 0.005
    assert abs(second.sum() / exact.sum() - 1) < 0.0015
