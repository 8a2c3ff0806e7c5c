"""Closed-form form factors. Tolerance 1e-3 absolute (the issue's bar); the contour
formula itself is exact, the residual is the receiver quadrature."""
import numpy as np
import pytest

import solver.cluster as cluster
from scenes import Builder
from solver.formfactor import point_polygon, regular_polygon, triangle_pair
from solver.hierarchy import Hierarchy, children_of
from solver.linking import initial_links
from solver.solve import Transport
from solver.visibility import RayCaster


def area_average(src, n=100, plane_z=0.0):
    u = (np.arange(n) + 0.5) / n
    X, Y = np.meshgrid(u, u)
    pts = np.stack([X.ravel(), Y.ravel(), np.full(X.size, plane_z)], 1)
    nrm = np.tile([0.0, 0.0, 1.0], (len(pts), 1))
    return point_polygon(pts, nrm, np.broadcast_to(src, (len(pts),) + src.shape)).mean()


@pytest.mark.parametrize("gap,expected", [(0.1, 0.826995), (1.0, 0.199825), (10.0, 0.003162)])
def test_parallel_unit_squares(gap, expected):
    src = np.array([[0, 0, gap], [1, 0, gap], [1, 1, gap], [0, 1, gap]], float)
    assert abs(area_average(src) - expected) < 1e-3


def test_perpendicular_squares_sharing_an_edge():
    src = np.array([[0, 0, 0], [1, 0, 0], [1, 0, 1], [0, 0, 1]], float)
    assert abs(area_average(src) - 0.200044) < 1e-3


def opposed_rectangles(a, b, c):
    """Form factor between directly opposed a x b rectangles c apart (Hottel's closed form)."""
    x, y = a / c, b / c
    return 2 / (np.pi * x * y) * (np.log(np.sqrt((1 + x * x) * (1 + y * y) / (1 + x * x + y * y)))
                                  + x * np.sqrt(1 + y * y) * np.arctan(x / np.sqrt(1 + y * y))
                                  + y * np.sqrt(1 + x * x) * np.arctan(y / np.sqrt(1 + x * x))
                                  - x * np.arctan(x) - y * np.arctan(y))


def rectangle_triangles(x0, y0, a, b, z):
    v = np.array([[x0, y0, z], [x0 + a, y0, z], [x0 + a, y0 + b, z], [x0, y0 + b, z]], float)
    return np.array([[v[0], v[1], v[2]], [v[0], v[2], v[3]]])


def pair_sum(ta, tb):
    """Throughput between triangle sets, summed over all pairs."""
    i, j = np.meshgrid(np.arange(len(ta)), np.arange(len(tb)), indexing="ij")
    return triangle_pair(ta[i.ravel()], tb[j.ravel()]).sum()


@pytest.mark.parametrize("gap", [1e-4, 1e-3, 0.01, 0.1, 1.0, 10.0])
def test_triangle_pair_opposed_rectangles(gap):
    # exact however thin the gap: a lamp 1 cm under a ceiling is 50 gaps wide
    ta = rectangle_triangles(0, 0, 1.0, 0.5, 0.0)
    tb = rectangle_triangles(0, 0, 1.0, 0.5, gap)[:, ::-1]
    assert pair_sum(ta, tb) / 0.5 == pytest.approx(opposed_rectangles(1.0, 0.5, gap), rel=1e-6, abs=1e-9)


def test_triangle_pair_thin_gap_offset_triangles():
    # offset triangles 1 cm apart, against point quadrature fine enough to resolve the gap
    # (4^7 sub-triangles of 0.4 cm), and reciprocal
    rng = np.random.default_rng(5)
    for _ in range(3):
        ta = np.array([[0, 0, 0], [0.5, 0, 0], [0, 0.5, 0]]) + rng.normal(0, 0.05, (3, 3)) * [1, 1, 0]
        tb = np.array([[0.2, -0.1, 0.01], [0.9, 0.1, 0.01], [0.1, 0.6, 0.01]]) + rng.normal(0, 0.05, (3, 3)) * [1, 1, 0]
        sub = ta[None]
        for _ in range(7):
            sub = children_of(sub).reshape(-1, 3, 3)
        x = sub.mean(axis=1)
        area = 0.5 * np.linalg.norm(np.cross(ta[1] - ta[0], ta[2] - ta[0]))
        quadrature = point_polygon(x, np.tile([0, 0, 1.0], (len(x), 1)), np.broadcast_to(tb, (len(x), 3, 3))).mean()
        g = triangle_pair(ta[None], tb[None])[0]
        assert g / area == pytest.approx(quadrature, abs=2e-5)
        assert triangle_pair(tb[None], ta[None])[0] == pytest.approx(g, rel=1e-7)


@pytest.mark.parametrize("radius,height", [(0.5, 1.0), (2.0, 0.3), (0.1, 5.0)])
def test_differential_area_to_coaxial_disk(radius, height):
    disk = regular_polygon(np.array([0, 0, height]), np.array([1.0, 0, 0]), np.array([0, 1.0, 0]), radius, radius,
                           sides=256)
    f = point_polygon(np.zeros((1, 3)), np.array([[0, 0, 1.0]]), disk[None])[0]
    assert abs(f - radius ** 2 / (height ** 2 + radius ** 2)) < 1e-3


def test_polygon_crossing_the_tangent_plane_is_clipped():
    # a vertical square centred on the point's plane: only its upper half counts
    sq = np.array([[-1, 1, -1], [1, 1, -1], [1, 1, 1], [-1, 1, 1]], float)
    top = np.array([[-1, 1, 0], [1, 1, 0], [1, 1, 1], [-1, 1, 1]], float)
    p, n = np.zeros((1, 3)), np.array([[0, 0, 1.0]])
    assert point_polygon(p, n, sq[None])[0] == pytest.approx(point_polygon(p, n, top[None])[0], abs=1e-12)


def test_closure_of_a_cube(monkeypatch):
    """Sum_j F_ij = 1 within 1e-3 from each face of a closed unit cube (exact links between
    input triangles with visibility; the cluster formula is switched off for this check)."""
    monkeypatch.setattr(cluster, "ADMISSIBLE", 0.0)
    s = Builder().box((0, 0, 0), (1, 1, 1), n=1).scene()
    h = Hierarchy(s.vertices[s.triangles])
    caster = RayCaster(s.vertices, s.triangles)
    cl = cluster.build_clusters(h)
    links, _ = initial_links(h, cl, caster, np.random.default_rng(0))
    assert (links.i >= 0).all() and (links.j >= 0).all()
    t = Transport(h, links, cl)
    rows = t.push(t.gather(np.ones(t.n)))[0::2]  # the inner (front) side of each triangle
    face = s.triangle_face
    per_face = np.bincount(face, rows * h.area) / np.bincount(face, h.area)
    assert np.abs(per_face - 1).max() < 1e-3


def test_closure_scaling_closes_rows_and_resumes_from_a_start():
    """closure.close scales a closed box's transport so every patch's form factors sum to 1
    (within 1e-6: at rho 0.999 the balancing closes rows to 1e-7, and a closed box has no
    rows held at CLOSURE_LIMIT), and a refinement round that starts from the result it
    already has stops at once with the same scalings (the warm start between rounds: one
    gather for the sure rows, one for the unsure part's test, two for the whole rows')."""
    from solver.closure import close

    s = Builder().box((0, 0, 0), (1, 1, 1), n=2).scene()
    h = Hierarchy(s.vertices[s.triangles])
    caster = RayCaster(s.vertices, s.triangles)
    cl = cluster.build_clusters(h)
    links, _ = initial_links(h, cl, caster, np.random.default_rng(0))
    t = Transport(h, links, cl)
    closed = np.zeros(t.n)
    t.unsure_scale, t.scale = close(t, closed)
    rows = t.apply(np.ones(t.n)) / t.area_leaf
    inner = rows[0::2]  # the box's inside; the outside sides see nothing and stay unscaled
    assert np.abs(inner - 1).max() < 1e-6
    calls = []
    gather = t.gather
    t.gather = lambda *a: calls.append(1) or gather(*a)
    again = close(t, closed, np.stack([t.unsure_scale, t.scale], 1))
    assert len(calls) <= 4
    assert np.abs(again[0] - t.unsure_scale).max() < 1e-6 and np.abs(again[1] - t.scale).max() < 1e-6


def test_closure_rescales_the_unsure_part_and_leaves_the_rest():
    """With the closed box's throughputs all 5 % too high and half of each marked unsure,
    the closure takes the excess out of the unsure half alone: rows close to 1e-6 and the
    whole-row scaling stays at 1 within 1e-6 (scaling whole rows would move light along links
    that are right: a ceiling over a lamp 5 cm under it baked a room 0.8 % bright)."""
    from solver.closure import close

    s = Builder().box((0, 0, 0), (1, 1, 1), n=2).scene()
    h = Hierarchy(s.vertices[s.triangles])
    cl = cluster.build_clusters(h)
    links, _ = initial_links(h, cl, RayCaster(s.vertices, s.triangles), np.random.default_rng(0))
    links.G = links.G * 1.05
    links.unsure = 0.5 * links.G
    t = Transport(h, links, cl)
    u, d = close(t, np.zeros(t.n))
    inner = slice(0, None, 2)
    assert np.abs(t.apply(np.ones(t.n))[inner] / t.area_leaf[inner] - 1).max() < 1e-6
    assert np.abs(d[inner] - 1).max() < 1e-6
    assert np.abs(u[inner] ** 2 - (1 / 1.05 - 0.5) / 0.5).max() < 0.05


def test_triangle_pair_invariants_on_random_facing_pairs():
    # reciprocal, scale-free (G ~ s^2), at most either area, and the differential limit far away
    rng = np.random.default_rng(11)
    n = 200
    ta = rng.random((n, 3, 3)) * [1, 1, 0]
    tb = rng.random((n, 3, 3)) * [1, 1, 0] + [0, 0, 1]
    tb[:, :, 2] = (10 ** rng.uniform(-3, 0.5, n))[:, None]
    area_a = 0.5 * np.linalg.norm(np.cross(ta[:, 1] - ta[:, 0], ta[:, 2] - ta[:, 0]), axis=1)
    area_b = 0.5 * np.linalg.norm(np.cross(tb[:, 1] - tb[:, 0], tb[:, 2] - tb[:, 0]), axis=1)
    g = triangle_pair(ta, tb)
    # (each within 3e-7 of the form factor, so the two directions within that of the smaller area)
    assert (np.abs(triangle_pair(tb, ta) - g) <= 1e-6 * g + 3e-7 * np.minimum(area_a, area_b)).all()
    assert np.allclose(triangle_pair(7.0 * ta, 7.0 * tb), 49.0 * g, rtol=1e-9, atol=1e-15)
    assert (g >= 0).all() and (g <= np.minimum(area_a, area_b) * (1 + 1e-9)).all()
    far = triangle_pair(ta[:5] * 1e-3, tb[:5] * 1e-3 + [0, 0, 1.0])
    ca, cb = ta[:5].mean(axis=1) * 1e-3, tb[:5].mean(axis=1) * 1e-3 + [0, 0, 1.0]
    d = cb - ca
    r2 = (d * d).sum(axis=1)
    point = area_a[:5] * 1e-6 * area_b[:5] * 1e-6 * d[:, 2] ** 2 / (np.pi * r2 * r2)
    assert np.allclose(far, point, rtol=1e-4)
