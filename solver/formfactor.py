"""Exact unoccluded form factors: differential area -> polygon (Lambert's contour formula).

    F(x, n -> P) = 1/(2 pi) * | sum_k  gamma_k * n . (R_k x R_k+1) / |R_k x R_k+1| |

with R_k the vectors from x to the polygon's vertices and gamma_k the angle
between R_k and R_k+1. The polygon is first clipped to the half-space in front
of x, so the formula holds for polygons that cross the tangent plane, and it is
exact at any distance (no 1/r^2 point approximation, which explodes at contact).
Convex polygons that cross the plane are summed edge by edge without building the
clipped polygon (_clipped_convex); the general clip is kept for the rest.
"""
from __future__ import annotations

import numpy as np

# Vertices closer than this (relative to the polygon's size) to the point are dropped:
# the spherical contour then jumps straight from the previous to the next vertex,
# which is the correct limit for a point on the polygon's boundary.
_DEGENERATE = 1e-12


def clip_to_halfspace(points: np.ndarray, normals: np.ndarray, poly: np.ndarray):
    """Clip polygons (N, K, 3) to {y : (y - x) . n >= 0}.

    Returns (N, 2K, 3) vertices and an (N, 2K) validity mask; invalid slots are
    filled with the previous valid vertex, so they form zero-length edges.
    """
    n_rows, k, _ = poly.shape
    d = np.einsum("nkc,nc->nk", poly - points[:, None, :], normals)
    nxt = np.roll(np.arange(k), -1)
    a, b = poly, poly[:, nxt]
    da, db = d, d[:, nxt]
    keep_a = da >= 0
    cross = (da >= 0) != (db >= 0)
    t = np.where(cross, da / np.where(cross, da - db, 1.0), 0.0)
    inter = a + t[..., None] * (b - a)
    out = np.empty((n_rows, 2 * k, 3))
    out[:, 0::2] = a
    out[:, 1::2] = inter
    valid = np.empty((n_rows, 2 * k), dtype=bool)
    valid[:, 0::2] = keep_a
    valid[:, 1::2] = cross
    return out, valid


def _forward_fill(verts, valid):
    m = verts.shape[1]
    idx = np.where(valid, np.arange(m), -1)
    filled = np.maximum.accumulate(idx, axis=1)
    last = filled[:, -1:]
    filled = np.where(filled < 0, last, filled)
    any_valid = last[:, 0] >= 0
    filled = np.where(filled < 0, 0, filled)
    return np.take_along_axis(verts, filled[..., None], axis=1), any_valid


def _contour(x: np.ndarray, y: np.ndarray, z: np.ndarray, n: tuple) -> np.ndarray:
    """Lambert's sum for vertex vectors given per coordinate, (K, N) each, seen from points
    with normals n = (nx, ny, nz), (N,) each. One (N,) pass per edge: reductions over the tiny
    vertex axis and strided xyz triples cost numpy more than the arithmetic (this runs ~10^8
    times a bake)."""
    k_count = x.shape[0]
    total = np.zeros(x.shape[1])
    for k in range(k_count):
        m = (k + 1) % k_count
        total += _edge_term(x[k], y[k], z[k], x[m], y[m], z[m], *n)
    return np.minimum(np.abs(total) / (2 * np.pi), 1.0)


def _edge_term(ax, ay, az, bx, by, bz, nx, ny, nz):
    """gamma n . (a x b) / |a x b| for the contour edge a -> b."""
    cx = ay * bz - az * by
    cy = az * bx - ax * bz
    cz = ax * by - ay * bx
    clen = np.sqrt(cx * cx + cy * cy + cz * cz)
    gamma = np.arctan2(clen, ax * bx + ay * by + az * bz)
    # a zero cross product has a zero projection too: the term is 0, not 0/0
    return gamma * (cx * nx + cy * ny + cz * nz) / np.maximum(clen, 1e-300)


def _clipped_convex(x, y, z, height, n):
    """Lambert's sum over the part in front of the point of convex polygons given as (K, N)
    vertex vectors with their heights over the tangent plane, edge by edge: an edge keeps its
    part in front, and the segment from where the contour leaves the half-space to where it
    comes back closes it. Returns (sums (N,), ok (N,), the crossings' least distance to the
    point (N,)): rows with more than one exit are not convex, and are left to the general path.
    n: the points' normals as in _contour."""
    k_count, rows = x.shape
    inside = height >= 0
    total = np.zeros(rows)
    exit_p = np.zeros((3, rows))
    entry_p = np.zeros((3, rows))
    exits = np.zeros(rows, dtype=np.int8)
    closest = np.full(rows, np.inf)  # of the crossings, to the point
    for k in range(k_count):
        m = (k + 1) % k_count
        ia, ib = inside[k], inside[m]
        cross = ia != ib
        t = np.where(cross, height[k] / np.where(cross, height[k] - height[m], 1.0), 0.0)
        a = (x[k], y[k], z[k])
        b = (x[m], y[m], z[m])
        mid = tuple(a[c] + t * (b[c] - a[c]) for c in range(3))
        start = tuple(np.where(ia, a[c], mid[c]) for c in range(3))
        end = tuple(np.where(ib, b[c], mid[c]) for c in range(3))
        total += np.where(ia | ib, _edge_term(*start, *end, *n), 0.0)
        leave, enter = ia & ~ib, ~ia & ib
        for c in range(3):
            exit_p[c] = np.where(leave, mid[c], exit_p[c])
            entry_p[c] = np.where(enter, mid[c], entry_p[c])
        exits += leave
        closest = np.where(cross, np.minimum(closest, np.sqrt(mid[0] ** 2 + mid[1] ** 2 + mid[2] ** 2)), closest)
    total += np.where(exits == 1, _edge_term(*exit_p, *entry_p, *n), 0.0)
    return np.minimum(np.abs(total) / (2 * np.pi), 1.0), exits <= 1, closest


def _per_coordinate(poly: np.ndarray, points: np.ndarray):
    """(K, N) C-ordered arrays x, y, z of the vectors from the points (N, 3) to the vertices
    (N, K, 3) (left to itself, numpy would lay the result out like the transposed input)."""
    n, k, _ = poly.shape
    out = np.empty((3, k, n))
    for c in range(3):
        np.subtract(poly[:, :, c].T, points[:, c], out=out[c])
    return out[0], out[1], out[2]


def _per_component(v: np.ndarray) -> tuple:
    """(N, 3) -> three contiguous (N,) arrays."""
    return tuple(np.ascontiguousarray(v[:, c]) for c in range(3))


def point_polygon(points: np.ndarray, normals: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """(N,) unoccluded form factor from the point x (with unit normal n) to the polygon.

    points, normals: (N, 3); poly: (N, K, 3) vertices in order (either winding).
    Only the part of the polygon in front of x counts.
    """
    x, y, z = _per_coordinate(poly, points)
    n = _per_component(normals)
    height = x * n[0] + y * n[1] + z * n[2]
    size = np.maximum(np.maximum(np.abs(x).max(axis=0), np.abs(y).max(axis=0)), np.abs(z).max(axis=0))
    # polygons well in front of the point need no clipping (the common case, and the fast one)
    clear = height.min(axis=0) > 1e-9 * np.maximum(size, 1e-300)
    out = np.zeros(len(points))
    if clear.all():
        return _contour(x, y, z, n)
    if clear.any():
        ci = np.flatnonzero(clear)  # integer indices: a boolean mask over (N, K, 3) is ~30x slower
        out[ci] = _contour(x[:, ci], y[:, ci], z[:, ci], tuple(c[ci] for c in n))
    rest = np.flatnonzero(~clear & (height.max(axis=0) > 0))
    if len(rest):
        xr, yr, zr, hr = x[:, rest], y[:, rest], z[:, rest], height[:, rest]
        # a vertex at the point itself (contact) is dropped by the general path, whose contour
        # then jumps from its neighbour to its neighbour; so are crossings at the point
        # (the polygon's span, from the point-relative vertices already laid out per coordinate)
        dx, dy, dz = (c - c.mean(axis=0) for c in (xr, yr, zr))
        span = np.sqrt((dx * dx + dy * dy + dz * dz).max(axis=0))
        tiny = 1e3 * _DEGENERATE * np.maximum(span, 1e-300)
        f, ok, closest = _clipped_convex(xr, yr, zr, hr, tuple(c[rest] for c in n))
        near = (np.sqrt(xr * xr + yr * yr + zr * zr) <= tiny).any(axis=0) | (closest <= tiny)
        out[rest] = f
        slow = rest[near | ~ok]
        if len(slow):
            out[slow] = _clipped(points[slow], normals[slow], poly[slow])
    return out


def _clipped(points, normals, poly):
    """The general clip, for any polygon: vertices at the point are dropped (see _DEGENERATE)."""
    clipped, valid = clip_to_halfspace(points, normals, poly)
    r = clipped - points[:, None, :]
    size = np.linalg.norm(poly - poly.mean(axis=1, keepdims=True), axis=2).max(axis=1)
    rlen = np.linalg.norm(r, axis=2)
    valid &= rlen > _DEGENERATE * np.maximum(size, 1e-300)[:, None]
    verts, any_valid = _forward_fill(clipped, valid)
    return np.where(any_valid, _contour(*_per_coordinate(verts, points), _per_component(normals)), 0.0)


def regular_polygon(centre, axis_u, axis_v, radius_u, radius_v, sides=48):
    """(sides, 3) polygon with the same area as the ellipse it stands for."""
    ang = (np.arange(sides) + 0.5) * 2 * np.pi / sides
    # area of a regular n-gon inscribed in the unit circle is n/2 sin(2 pi / n)
    grow = np.sqrt(np.pi / (sides / 2 * np.sin(2 * np.pi / sides)))
    return (centre + grow * (np.cos(ang)[:, None] * radius_u * axis_u + np.sin(ang)[:, None] * radius_v * axis_v))


# Gauss-Legendre rule per piece of the outer edge in triangle_pair, and the pieces: around
# each place where the other edge comes close (its ends' and the lines' nearest points) the
# outer edge is cut at geometric distances from that distance up to the edges' length
# (5 cuts a side and 5 points: form factors within 3e-7 of a 16-cut, 12-point rule, at gaps of
# 1e-4 to 4 of the triangles' size; 4 points: 2.4e-6)
_GAUSS_X, _GAUSS_W = np.polynomial.legendre.leggauss(5)
_GRADES = 5
_NEAR = 0.5  # edges nearer than this share of their lengths get the graded cuts ...
_PLAIN_PIECES = 3  # ... the rest even pieces
_EDGE_CHUNK = 4096


def triangle_pair(ta: np.ndarray, tb: np.ndarray) -> np.ndarray:
    """(N,) unoccluded throughput A_a F_ab (m^2) between triangles ta, tb (N, 3, 3), each wholly
    in front of the other (the caller checks): Sparrow's double contour integral,

        A_a F_ab = 1/(2 pi) | sum_ij (e_i . e_j) int_ei int_ej ln r dt ds |,

    over the 3 x 3 edge pairs, the inner integral in closed form and the outer by a Gauss rule
    graded towards where the edges come close. Unlike point quadrature over a, its accuracy
    does not depend on a's size against the gap between them (a lamp 1 cm under a ceiling):
    within 3e-7 of the form factor for gaps of 1e-4 to 4 sizes. (Edges in contact, where two
    walls meet, are outside that: perpendicular squares sharing an edge come out 5e-5 high.)"""
    nxt = [1, 2, 0]
    pa, da = ta, ta[:, nxt] - ta  # (N, 3, 3): edge starts and vectors
    pb, db = tb, tb[:, nxt] - tb
    p0 = np.repeat(pa, 3, axis=1).reshape(-1, 3)  # edge pairs (i, j) in row-major order
    d0 = np.repeat(da, 3, axis=1).reshape(-1, 3)
    q0 = np.tile(pb, (1, 3, 1)).reshape(-1, 3)
    e0 = np.tile(db, (1, 3, 1)).reshape(-1, 3)
    total = np.zeros(len(p0))
    for lo in range(0, len(p0), _EDGE_CHUNK):
        s = slice(lo, lo + _EDGE_CHUNK)
        total[s] = _edge_pair(p0[s], d0[s], q0[s], e0[s])
    return np.abs(total.reshape(-1, 9).sum(axis=1)) / (2 * np.pi)


def _edge_pair(p0, dp, q0, dq):
    """(M,) (e_p . e_q) int int ln r over edges p0 + s dp, q0 + t dq (s, t in [0, 1])."""
    lp = np.linalg.norm(dp, axis=1)
    lq = np.linalg.norm(dq, axis=1)
    up = dp / np.maximum(lp, 1e-300)[:, None]
    uq = dq / np.maximum(lq, 1e-300)[:, None]
    cos = np.einsum("mc,mc->m", up, uq)
    out = np.zeros(len(p0))
    live = np.flatnonzero((np.abs(cos) > 1e-12) & (lp > 0) & (lq > 0))
    if not len(live):
        return out
    p0, up, lp, q0, uq, lq = p0[live], up[live], lp[live], q0[live], uq[live], lq[live]
    # where along p the other edge comes close: its two ends' feet and the lines' nearest point
    q1 = q0 + uq * lq[:, None]
    at, near = [], []
    for q in (q0, q1):
        s = np.einsum("mc,mc->m", q - p0, up)
        at.append(s)
        near.append(np.linalg.norm(q - p0 - s[:, None] * up, axis=1))
    w = q0 - p0
    c = cos[live]
    det = 1.0 - c * c
    skew = det > 1e-12
    s_line = np.where(skew, (np.einsum("mc,mc->m", w, up) - c * np.einsum("mc,mc->m", w, uq))
                      / np.where(skew, det, 1.0), at[0])
    t_line = np.clip(np.einsum("mc,mc->m", p0 + s_line[:, None] * up - q0, uq), 0.0, lq)
    at.append(s_line)
    near.append(np.linalg.norm(p0 + s_line[:, None] * up - (q0 + t_line[:, None] * uq), axis=1))
    span = lp + lq
    d_min = np.minimum.reduce(near)
    graded = np.flatnonzero(d_min < _NEAR * span)
    plain = np.flatnonzero(d_min >= _NEAR * span)
    out_live = np.zeros(len(live))
    if len(plain):  # edges apart by more than a share of their length: even pieces
        cuts = lp[plain, None] * np.linspace(0.0, 1.0, _PLAIN_PIECES + 1)
        out_live[plain] = _outer(cuts, p0[plain], up[plain], q0[plain], uq[plain], lq[plain], c[plain])
    if len(graded):  # cut geometrically towards where they come close
        g = graded
        cuts = [np.zeros(len(g)), lp[g]]
        for s, d in zip(at, near):
            s, d = s[g], np.maximum(d[g], 1e-9 * span[g])
            step = np.maximum(span[g] / d, 1.0) ** (1.0 / (_GRADES - 1))
            for m in range(_GRADES):
                off = d * step ** m
                cuts += [s - off, s + off]
            cuts.append(s)
        cuts = np.sort(np.clip(np.stack(cuts, 1), 0.0, lp[g, None]), axis=1)  # (M, pieces + 1)
        out_live[g] = _outer(cuts, p0[g], up[g], q0[g], uq[g], lq[g], c[g])
    out[live] = c * out_live
    return out


def _outer(cuts, p0, up, q0, uq, lq, c):
    """(M,) int over s (the Gauss rule on the pieces between cuts (M, K)) of the inner integral
    int_0^lq ln |x(s) - (q0 + t uq)| dt, x(s) = p0 + s up, in closed form."""
    half = 0.5 * np.diff(cuts, axis=1)
    mid = 0.5 * (cuts[:, 1:] + cuts[:, :-1])
    s = (mid[:, :, None] + half[:, :, None] * _GAUSS_X).reshape(len(p0), -1)  # (M, Q)
    wts = (half[:, :, None] * _GAUSS_W).reshape(len(p0), -1)
    # the inner integral in closed form: int_0^lq ln |x - (q0 + t uq)| dt for x = p0 + s up
    t0 = np.einsum("mc,mc->m", p0 - q0, uq)[:, None] + s * c[:, None]  # foot of x along q
    wx = (p0 - q0)[:, None, :] + s[:, :, None] * up[:, None, :]
    h2 = np.maximum(np.einsum("mqc,mqc->mq", wx, wx) - t0 * t0, 0.0)
    h = np.sqrt(h2)

    def antiderivative(u):  # of ln sqrt(u^2 + h^2) in u
        return 0.5 * u * np.log(np.maximum(u * u + h2, 1e-300)) - u + h * np.arctan2(u, h)

    inner = antiderivative(lq[:, None] - t0) - antiderivative(-t0)
    return (wts * inner).sum(axis=1)
