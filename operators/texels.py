"""Texture bake points: texel centres covered by a mesh's UV triangles, and margin filling.

Pure numpy. Texel (x, y) has its centre at UV ((x + 0.5) / W, (y + 0.5) / H); a texel covered
by several triangles belongs to the first (as Blender's bake rasteriser keeps the first hit).
"""
from __future__ import annotations

import numpy as np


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
