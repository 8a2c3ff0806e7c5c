"""Lightmap UVs for the Cornell box of ``tests.scenes.cornell`` (pure numpy).

Every wall is one grid, so its UVs are the grid's own parameters and fill the unit square.
A block has five face grids of (n+1)^2 vertices each; face f goes to cell (f % 3, f // 3)
of a 3 x 2 atlas, inset by ``PAD`` of the cell's side so islands never touch. The faces'
vertices are not shared, so one UV per vertex is a valid per-corner layout.

``lightmap_error`` is the measure the lightmap test and benchmark compare with Cycles by.
"""
from __future__ import annotations

import math

import numpy as np

PAD = 3.0 / 256.0  # inset of each block face inside its atlas cell (UV units)


def vertex_uvs(name: str, n_vertices: int, grid: int) -> np.ndarray:
    """(V, 2) float64 UV of every vertex of Cornell object ``name`` built with ``grid`` quads a side."""
    per_face = (grid + 1) ** 2
    k = np.arange(n_vertices)
    local = k % per_face
    uv = np.stack([local % (grid + 1), local // (grid + 1)], axis=1) / float(grid)
    if name in ("short_block", "tall_block"):
        face = k // per_face
        origin = np.stack([(face % 3) / 3.0, (face // 3) / 2.0], axis=1)
        size = np.array([1.0 / 3.0, 1.0 / 2.0])
        uv = origin + PAD + uv * (size - 2 * PAD)
    return uv


def apply(objects: dict, grid: int, name: str = "UVMap"):
    """Add UV map ``name`` with these UVs to each bpy object in ``{cornell name: object}``."""
    out = {}
    for key, ob in objects.items():
        if key == "camera" or ob.type != "MESH":
            continue
        me = ob.data
        uv = vertex_uvs(key, len(me.vertices), grid)
        corner_vert = np.empty(len(me.loops), dtype=np.int64)
        me.loops.foreach_get("vertex_index", corner_vert)
        layer = me.uv_layers.get(name) or me.uv_layers.new(name=name)
        layer.data.foreach_set("uv", uv[corner_vert].astype(np.float32).ravel())
        out[key] = uv[corner_vert]
    return out


def lightmap_error(ours, ref, noise, mask):
    """(raw, reference noise, noise-corrected) relative RMS of ours (H, W, 3) against ref, and count.

    Relative to our value (free of Cycles' noise, so dividing by it adds no bias), over the
    texels of mask brighter than 5 % of the reference's mean in ours or the reference (the
    floor under the blocks is black in both). noise: (H, W, 3) with the same noise as ref (half
    the difference of its two seeds), subtracted in quadrature: raw^2 = error^2 + noise^2."""
    ours, ref, noise = (np.asarray(a, dtype=np.float64) for a in (ours, ref, noise))
    floor = 0.05 * ref[mask].mean()
    m = mask & (np.maximum(ours.mean(axis=2), ref.mean(axis=2)) > floor)
    den = np.maximum(ours[m], floor)
    raw = math.sqrt(np.mean(((ours[m] - ref[m]) / den) ** 2))
    sig = math.sqrt(np.mean((noise[m] / den) ** 2))
    return raw, sig, math.sqrt(max(raw ** 2 - sig ** 2, 0.0)), int(m.sum())
