"""Texels of a mesh's UV layout: which triangle covers each texel centre, the samples a texel
averages (Cycles' box filter), the ring just outside the islands, and margin filling.

Pure numpy. Texel (x, y) has its centre at UV ((x + 0.5) / W, (y + 0.5) / H); a texel covered
by several triangles belongs to the first (as Blender's bake rasteriser keeps the first hit).
"""
from __future__ import annotations

import numpy as np

# Width of the box a texel averages, in texels: half a texel, as in Cycles' image bake, whose
# per-texel barycentric derivatives (Blender's bake_differentials) are half the true ones. With
# the whole texel, the texels a block's outline crosses on the Cornell floor came out 26 % RMS
# brighter than Cycles', 86 % of the floor lightmap's error.
FOOTPRINT = 0.5
# Texels by an edge (a block's outline, a shadow edge, the lamp's rim: their samples, or they and
# a neighbour, differ by more than EDGE_SPREAD of the brighter) are averaged over EDGE_SAMPLES^2
# samples instead: nine resolve the share of a texel on either side only to ninths, and miss a
# sliver of a few per cent altogether (Cycles averages hundreds of samples a texel).
EDGE_SPREAD = 0.25
EDGE_SAMPLES = 8


def rasterize(uv_tris: np.ndarray, width: int, height: int):
    """Texels whose centres fall in the UV triangles.

    uv_tris (T, 3, 2) UV coordinates. Returns (tri (N,) int, bary (N, 3), pixel (N,) int = y * width + x).
    """
    taken = np.zeros(width * height, dtype=bool)
    scale = np.array([width, height], dtype=np.float64)
    pts = uv_tris * scale - 0.5  # texel centres sit on integer coordinates
    out_t, out_b, out_p = [], [], []
    eps = 1e-9
    for t, (a, b, c) in enumerate(pts):
        lo = np.ceil(np.minimum(np.minimum(a, b), c) - eps).astype(np.int64)
        hi = np.floor(np.maximum(np.maximum(a, b), c) + eps).astype(np.int64)
        lo = np.maximum(lo, 0)
        hi = np.minimum(hi, [width - 1, height - 1])
        if (hi < lo).any():
            continue
        e1, e2 = b - a, c - a
        det = e1[0] * e2[1] - e2[0] * e1[1]
        if abs(det) < 1e-14:
            continue
        X, Y = np.meshgrid(np.arange(lo[0], hi[0] + 1), np.arange(lo[1], hi[1] + 1), indexing="xy")
        wx, wy = X.ravel() - a[0], Y.ravel() - a[1]
        l1 = (wx * e2[1] - e2[0] * wy) / det
        l2 = (e1[0] * wy - wx * e1[1]) / det
        l0 = 1.0 - l1 - l2
        pix = Y.ravel() * width + X.ravel()
        inside = (l0 >= -eps) & (l1 >= -eps) & (l2 >= -eps) & ~taken[pix]
        if not inside.any():
            continue
        pix = pix[inside]
        taken[pix] = True
        out_t.append(np.full(len(pix), t, dtype=np.int64))
        out_b.append(np.column_stack([l0[inside], l1[inside], l2[inside]]))
        out_p.append(pix)
    if not out_t:
        return np.zeros(0, np.int64), np.zeros((0, 3)), np.zeros(0, np.int64)
    return np.concatenate(out_t), np.clip(np.concatenate(out_b), 0.0, 1.0), np.concatenate(out_p)


def fill_margin(rgb: np.ndarray, filled: np.ndarray, margin: int):
    """Extend baked texels into ``margin`` rings of empty neighbours (mean of filled 8-neighbours).

    rgb (H, W, 3), filled (H, W) bool; both updated and returned. Keeps seams from showing
    the background when the texture is filtered or mip-mapped.
    """
    h, w = filled.shape
    for _ in range(max(0, margin)):
        if filled.all():
            break
        pad_v = np.pad(rgb * filled[..., None], ((1, 1), (1, 1), (0, 0)))
        pad_f = np.pad(filled.astype(np.float64), 1)
        acc = np.zeros_like(rgb)
        cnt = np.zeros((h, w))
        for dy in (-1, 0, 1):
            for dx in (-1, 0, 1):
                if dx == 0 and dy == 0:
                    continue
                acc += pad_v[1 + dy:1 + dy + h, 1 + dx:1 + dx + w]
                cnt += pad_f[1 + dy:1 + dy + h, 1 + dx:1 + dx + w]
        grow = ~filled & (cnt > 0)
        if not grow.any():
            break
        rgb[grow] = acc[grow] / cnt[grow][:, None]
        filled = filled | grow
    return rgb, filled


def box_filter(values, tri, bary, pixel, size, grad, uv_tris=None, neighbours=None, samples=3, chunk=1 << 16,
               check=None):
    """((N, 3) texel values, number of edge texels): each texel's footprint averaged over
    samples^2 points, or EDGE_SAMPLES^2 by an edge. values(tri (M,), bary (M, 3)) -> (M, 3);
    tri, bary, pixel (N,) the covered texels (rasterize); size (W, H); the rest as footprint()."""
    w, h = size
    rgb = np.zeros((len(tri), 3))
    spread = np.zeros(len(tri), dtype=bool)

    def average(ids, offs):
        ft, fb = footprint(tri[ids], bary[ids], grad, offs, uv_tris, neighbours)
        v = np.asarray(values(ft.ravel(), fb.reshape(-1, 3)), dtype=np.float64).reshape(len(ids), len(offs), 3)
        grey = v.mean(axis=2)
        return v.mean(axis=1), np.ptp(grey, axis=1) > EDGE_SPREAD * np.maximum(grey.mean(axis=1), 1e-30)

    offs = offsets(samples)
    for a in range(0, len(tri), chunk):
        ids = np.arange(a, min(len(tri), a + chunk))
        rgb[ids], spread[ids] = average(ids, offs)
        if check is not None:
            check()
    grey = np.zeros(w * h)
    grey[pixel] = rgb.mean(axis=1)
    covered = np.zeros(w * h, dtype=bool)
    covered[pixel] = True
    edge = np.flatnonzero(spread | (contrast(grey.reshape(h, w), covered.reshape(h, w)).reshape(-1)[pixel] > EDGE_SPREAD))
    offs = offsets(max(EDGE_SAMPLES, samples))
    for a in range(0, len(edge), chunk):
        ids = edge[a:a + chunk]
        rgb[ids] = average(ids, offs)[0]
        if check is not None:
            check()
    return rgb, len(edge)


def contrast(grey: np.ndarray, covered: np.ndarray) -> np.ndarray:
    """(H, W): (max - min) / max of the covered texels among each texel and its 8 neighbours
    (0 where they are all black), grey and covered (H, W)."""
    h, w = grey.shape
    hi = np.pad(np.where(covered, grey, -np.inf), 1, constant_values=-np.inf)
    lo = np.pad(np.where(covered, grey, np.inf), 1, constant_values=np.inf)
    top = np.full((h, w), -np.inf)
    bottom = np.full((h, w), np.inf)
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            top = np.maximum(top, hi[1 + dy:1 + dy + h, 1 + dx:1 + dx + w])
            bottom = np.minimum(bottom, lo[1 + dy:1 + dy + h, 1 + dx:1 + dx + w])
    return np.where(top > 0, (top - bottom) / np.where(top > 0, top, 1.0), 0.0)


def bary_gradients(uv_tris: np.ndarray, width: int, height: int) -> np.ndarray:
    """(T, 2, 3): d(barycentric)/d(texel x) and d/d(texel y) of each UV triangle (0 if degenerate)."""
    pts = uv_tris * np.array([width, height], dtype=np.float64)
    e1, e2 = pts[:, 1] - pts[:, 0], pts[:, 2] - pts[:, 0]
    det = e1[:, 0] * e2[:, 1] - e2[:, 0] * e1[:, 1]
    inv = np.where(np.abs(det) > 1e-14, 1.0 / np.where(np.abs(det) > 1e-14, det, 1.0), 0.0)
    d1 = np.stack([e2[:, 1], -e2[:, 0]], axis=1) * inv[:, None]  # (dl1/dx, dl1/dy)
    d2 = np.stack([-e1[:, 1], e1[:, 0]], axis=1) * inv[:, None]
    return np.stack([-(d1 + d2), d1, d2], axis=2)


def mirror(u: np.ndarray, top: np.ndarray) -> np.ndarray:
    """Cycles' bake_clamp_mirror_repeat: fold u back into [0, top] as a mirrored repeat."""
    top = np.maximum(top, 1e-12)
    q = u / top
    f = np.floor(q)
    r = q - f
    return np.where(f.astype(np.int64) & 1, 1.0 - r, r) * top


def offsets(samples: int) -> np.ndarray:
    """(samples^2, 2) stratified sample offsets inside a texel's footprint, in texels from its centre."""
    g = ((np.arange(samples) + 0.5) / samples - 0.5) * FOOTPRINT
    x, y = np.meshgrid(g, g, indexing="xy")
    return np.stack([x.ravel(), y.ravel()], axis=1)


def uv_neighbours(uv_tris: np.ndarray, tri_verts: np.ndarray) -> np.ndarray:
    """(T, 3): the triangle across the edge opposite each corner where the UV layout is continuous
    there (the same mesh edge with the same UVs on both sides), else -1."""
    n = len(uv_tris)
    out = np.full((n, 3), -1, dtype=np.int64)
    if n == 0:
        return out
    q = np.round(uv_tris * 2.0 ** 24).astype(np.int64)
    rows = []
    for k in range(3):
        a, b = (k + 1) % 3, (k + 2) % 3
        ka = np.column_stack([tri_verts[:, a], q[:, a]])
        kb = np.column_stack([tri_verts[:, b], q[:, b]])
        swap = (ka[:, 0] > kb[:, 0]) | ((ka[:, 0] == kb[:, 0]) & (ka[:, 1] > kb[:, 1]))
        lo = np.where(swap[:, None], kb, ka)
        hi = np.where(swap[:, None], ka, kb)
        rows.append(np.column_stack([lo, hi, np.arange(n), np.full(n, k)]))
    e = np.concatenate(rows)
    key = e[:, :6]
    order = np.lexsort(key.T[::-1])
    e, key = e[order], key[order]
    start = np.flatnonzero(np.r_[True, np.any(key[1:] != key[:-1], axis=1)])
    length = np.diff(np.r_[start, len(e)])
    pair = start[length == 2]  # an edge of exactly two triangles (more: no single continuation)
    (t1, k1), (t2, k2) = e[pair, 6:].T, e[pair + 1, 6:].T
    out[t1, k1] = t2
    out[t2, k2] = t1
    return out


def footprint(tri: np.ndarray, bary: np.ndarray, grad: np.ndarray, offs: np.ndarray, uv_tris=None, neighbours=None):
    """Triangle (N, S) and barycentrics (N, S, 3) of the S samples of N texels: the texel's box
    mapped through its triangle.

    A sample that leaves the triangle continues into the neighbour across that edge where the
    UV layout is continuous (uv_tris (T, 3, 2), neighbours from uv_neighbours); elsewhere, at
    the border of a UV island, it is folded back into its own triangle as Cycles' bake does
    (bake_clamp_mirror_repeat). tri (N,), bary (N, 3) at the texel centres; grad (T, 2, 3)
    from bary_gradients (in texel units of the same image); offs (S, 2)."""
    b = bary[:, None, :] + np.einsum("sk,nkc->nsc", offs, grad[tri])
    t = np.repeat(tri[:, None], len(offs), axis=1)
    out = t.copy()
    outside = b.min(axis=2) < -1e-12
    moved = np.zeros(outside.shape, dtype=bool)
    if neighbours is not None and outside.any():
        i, j = np.nonzero(outside)
        k = np.argmin(b[i, j], axis=1)
        nb = neighbours[t[i, j], k]
        ok = nb >= 0
        i, j, nb = i[ok], j[ok], nb[ok]
        uv = np.einsum("nk,nkc->nc", b[i, j], uv_tris[t[i, j]])
        b2 = _barycentric_2d(uv_tris[nb], uv)
        inside = b2.min(axis=1) >= -1e-9
        i, j, nb = i[inside], j[inside], nb[inside]
        b[i, j] = np.clip(b2[inside], 0.0, 1.0)
        out[i, j] = nb
        moved[i, j] = True
    u = mirror(b[..., 0], np.ones(b.shape[:2]))
    v = mirror(b[..., 1], 1.0 - u)
    folded = np.stack([u, v, np.clip(1.0 - u - v, 0.0, 1.0)], axis=2)
    keep = ~outside | moved
    return out, np.where(keep[..., None], b, folded)


def _barycentric_2d(uv_tris: np.ndarray, p: np.ndarray) -> np.ndarray:
    e1, e2 = uv_tris[:, 1] - uv_tris[:, 0], uv_tris[:, 2] - uv_tris[:, 0]
    det = e1[:, 0] * e2[:, 1] - e2[:, 0] * e1[:, 1]
    det = np.where(np.abs(det) > 1e-300, det, 1e-300)
    w = p - uv_tris[:, 0]
    l1 = (w[:, 0] * e2[:, 1] - e2[:, 0] * w[:, 1]) / det
    l2 = (e1[:, 0] * w[:, 1] - w[:, 0] * e1[:, 1]) / det
    return np.stack([1 - l1 - l2, l1, l2], axis=1)


def ring(uv_tris: np.ndarray, tri: np.ndarray, pixel: np.ndarray, width: int, height: int):
    """Empty texels next to covered ones, each with the nearest point of a neighbouring texel's
    triangle: (tri (R,), bary (R, 3) on that triangle, pixel (R,)).

    Baking these from the surface (rather than copying a neighbour) makes the texels on both
    sides of a UV seam hold values of the same surface points, so bilinear filtering across
    the seam matches on both sides."""
    owner = np.full(width * height, -1, dtype=np.int64)
    owner[pixel] = tri
    grid = owner.reshape(height, width)
    pad = np.pad(grid, 1, constant_values=-1)
    empty = grid < 0
    ys, xs = np.nonzero(empty)
    cand_t, cand_p = [], []
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            if dx == 0 and dy == 0:
                continue
            t = pad[1 + ys + dy, 1 + xs + dx]
            ok = t >= 0
            cand_t.append(t[ok])
            cand_p.append((ys * width + xs)[ok])
    if not cand_t or not sum(len(c) for c in cand_t):
        return np.zeros(0, np.int64), np.zeros((0, 3)), np.zeros(0, np.int64)
    ct, cp = np.concatenate(cand_t), np.concatenate(cand_p)
    pts = uv_tris[ct] * np.array([width, height], dtype=np.float64) - 0.5
    c = np.stack([cp % width, cp // width], axis=1).astype(np.float64)
    near = _nearest_on_triangle(pts, c)
    dist = np.linalg.norm(np.einsum("nk,nkc->nc", near, pts) - c, axis=1)
    # per empty texel, the candidate triangle whose nearest point is closest
    order = np.lexsort((dist, cp))
    cp, ct, near = cp[order], ct[order], near[order]
    first = np.r_[True, cp[1:] != cp[:-1]]
    return ct[first], near[first], cp[first]


def _nearest_on_triangle(pts: np.ndarray, c: np.ndarray) -> np.ndarray:
    """(N, 3) barycentrics of the point of 2D triangles pts (N, 3, 2) nearest to c (N, 2)."""
    best = np.zeros((len(c), 3))
    best_d = np.full(len(c), np.inf)
    b = _barycentric_2d(pts, c)
    inside = b.min(axis=1) >= 0
    best[inside] = b[inside]
    best_d[inside] = 0.0
    for i, j in ((0, 1), (1, 2), (2, 0)):
        a, b = pts[:, i], pts[:, j]
        ab = b - a
        t = np.clip(((c - a) * ab).sum(1) / np.maximum((ab * ab).sum(1), 1e-300), 0.0, 1.0)
        d = np.linalg.norm(a + t[:, None] * ab - c, axis=1)
        better = d < best_d
        bb = np.zeros((len(c), 3))
        bb[:, i] = 1 - t
        bb[:, j] = t
        best[better] = bb[better]
        best_d[better] = d[better]
    return best
