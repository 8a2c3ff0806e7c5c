"""Blender materials -> diffuse albedo and emitted radiance per face, in Cycles' terms.

Understood surfaces (what the material output's Surface socket is linked to):
Principled BSDF, Diffuse BSDF, Emission. A Base Color / Color input may be linked
to an Image Texture node; it is averaged over each face through the mesh's
render UV map. Anything else uses ``DEFAULT_ALBEDO`` with one warning naming the
material (as does an input linked to an unsupported node: its socket value is used).

albedo = base colour x (1 - metallic) x (1 - transmission); emission = colour x strength.
"""
from __future__ import annotations

from dataclasses import dataclass

import bpy
import numpy as np

DEFAULT_ALBEDO = (0.8, 0.8, 0.8)  # Cycles' surface for faces without a material


@dataclass
class Surface:
    albedo: np.ndarray  # (3,) linear RGB, used where no texture
    emission: np.ndarray  # (3,) radiance
    albedo_image: np.ndarray | None = None  # (H, W, 3) linear RGB multiplied onto albedo_scale
    albedo_scale: float = 1.0  # (1 - metallic)(1 - transmission) applied to the image
    uv_map: str | None = None  # None: the mesh's render UV map


def _socket(node, *names):
    for n in names:
        s = node.inputs.get(n)
        if s is not None:
            return s
    return None


def _value(node, names, default):
    s = _socket(node, *names)
    if s is None:
        return default
    v = s.default_value
    try:
        return np.array(v[:3], dtype=np.float64)
    except TypeError:
        return float(v)


def _output_surface_node(mat):
    tree = mat.node_tree
    outs = [n for n in tree.nodes if n.bl_idname == "ShaderNodeOutputMaterial"]
    if not outs:
        return None
    active = [n for n in outs if n.is_active_output and n.target in ("ALL", "CYCLES")] or \
             [n for n in outs if n.target in ("ALL", "CYCLES")] or outs
    surf = active[0].inputs.get("Surface")
    if surf is None or not surf.is_linked:
        return None
    node = surf.links[0].from_node
    while node.bl_idname == "NodeReroute" and node.inputs[0].is_linked:
        node = node.inputs[0].links[0].from_node
    return node


def _linked_image(socket):
    """(H, W, 3) linear pixels of an Image Texture node linked to socket, its UV map name, or (None, None)."""
    if socket is None or not socket.is_linked:
        return None, None, False
    node = socket.links[0].from_node
    if node.bl_idname != "ShaderNodeTexImage" or node.image is None:
        return None, None, True
    uv_map = None
    vec = node.inputs.get("Vector")
    if vec is not None and vec.is_linked:
        src = vec.links[0].from_node
        if src.bl_idname == "ShaderNodeUVMap" and src.uv_map:
            uv_map = src.uv_map
    return image_pixels(node.image), uv_map, False


def image_pixels(image) -> np.ndarray | None:
    w, h = image.size
    if w == 0 or h == 0:
        return None
    c = image.channels
    buf = np.empty(w * h * c, dtype=np.float32)
    image.pixels.foreach_get(buf)
    rgb = buf.reshape(h, w, c)[:, :, :3].astype(np.float64) if c >= 3 else \
        np.repeat(buf.reshape(h, w, c)[:, :, :1], 3, axis=2).astype(np.float64)
    space = image.colorspace_settings.name
    if not image.is_float and space.lower().startswith("srgb"):
        rgb = np.where(rgb <= 0.04045, rgb / 12.92, ((rgb + 0.055) / 1.055) ** 2.4)
    return rgb


def surface_of(mat, warn) -> Surface:
    """The diffuse surface a Cycles bake sees for ``mat`` (None = no material), its values checked."""
    surf = _surface(mat, warn)
    if mat is None:
        return surf
    for what, v in (("albedo", surf.albedo), ("emission", surf.emission)):
        if not np.isfinite(v).all():
            warn(f"material '{mat.name}': non-finite {what} set to 0")
    surf.albedo = np.where(np.isfinite(surf.albedo), surf.albedo, 0.0)
    surf.emission = np.where(np.isfinite(surf.emission), surf.emission, 0.0)
    if (surf.emission < 0).any():
        warn(f"material '{mat.name}': negative emission ({surf.emission.min():.3g}) set to 0")
        surf.emission = np.maximum(surf.emission, 0.0)
    if (surf.albedo < 0).any():
        warn(f"material '{mat.name}': negative albedo ({surf.albedo.min():.3g}) set to 0")
        surf.albedo = np.maximum(surf.albedo, 0.0)
    if surf.albedo.max() >= 1:  # the solver clamps; say which material it was
        warn(f"material '{mat.name}': albedo of 1 or more ({surf.albedo.max():.3g}) clamped to 0.999")
    return surf


def _surface(mat, warn) -> Surface:
    if mat is None:
        return Surface(np.array(DEFAULT_ALBEDO), np.zeros(3))
    if mat.node_tree is None or not _uses_nodes(mat):
        return Surface(np.array(mat.diffuse_color[:3], dtype=np.float64), np.zeros(3))
    node = _output_surface_node(mat)
    kind = node.bl_idname if node is not None else None
    if kind == "ShaderNodeBsdfPrincipled":
        base_socket = _socket(node, "Base Color")
        metallic = float(np.clip(_value(node, ["Metallic"], 0.0), 0, 1))
        transmission = float(np.clip(_value(node, ["Transmission Weight", "Transmission"], 0.0), 0, 1))
        emission = np.asarray(_value(node, ["Emission Color", "Emission"], np.zeros(3))) * \
            float(_value(node, ["Emission Strength"], 1.0))
        for name in ("Metallic", "Transmission Weight", "Transmission", "Emission Color", "Emission",
                     "Emission Strength"):
            s = node.inputs.get(name)
            if s is not None and s.is_linked:
                warn(f"material '{mat.name}': '{name}' is linked; using its socket value")
        scale = (1.0 - metallic) * (1.0 - transmission)
        base = _value(node, ["Base Color"], np.array(DEFAULT_ALBEDO))
        image, uv_map, unsupported = _linked_image(base_socket)
        if unsupported:
            warn(f"material '{mat.name}': 'Base Color' is linked to a node other than an image; "
                 f"using its socket value")
        return Surface(base * scale, emission, image, scale, uv_map)
    if kind == "ShaderNodeBsdfDiffuse":
        color_socket = _socket(node, "Color")
        image, uv_map, unsupported = _linked_image(color_socket)
        if unsupported:
            warn(f"material '{mat.name}': 'Color' is linked to a node other than an image; using its socket value")
        return Surface(_value(node, ["Color"], np.array(DEFAULT_ALBEDO)), np.zeros(3), image, 1.0, uv_map)
    if kind == "ShaderNodeEmission":
        e = np.asarray(_value(node, ["Color"], np.ones(3))) * float(_value(node, ["Strength"], 1.0))
        return Surface(np.zeros(3), e)
    warn(f"material '{mat.name}': surface '{node.name if node is not None else 'none'}' is not a Principled, "
         f"Diffuse or Emission shader; using grey albedo {DEFAULT_ALBEDO[0]}")
    return Surface(np.array(DEFAULT_ALBEDO), np.zeros(3))


# Barycentric sample points of a triangle: the 15 interior points of a 6-step lattice.
def _lattice(n=6):
    pts = [(i, j) for i in range(1, n) for j in range(1, n) if i + j < n]
    b = np.array(pts, dtype=np.float64) / n
    return np.column_stack([1 - b.sum(1), b[:, 0], b[:, 1]])


_BARY = _lattice()


def average_image(image: np.ndarray, uv_tris: np.ndarray, weights: np.ndarray, face: np.ndarray,
                  nfaces: int) -> np.ndarray:
    """Mean colour of ``image`` over faces, given their fan triangles in UV space.

    uv_tris (T, 3, 2) UV corners; weights (T,) world-space triangle areas; face (T,) face index.
    Returns (nfaces, 3); faces without triangles get NaN. Lookups wrap (Image Texture's Repeat)
    and are nearest-texel, which is exact enough for a mean over a face.
    """
    h, w, _ = image.shape
    uv = np.einsum("sk,tkd->tsd", _BARY, uv_tris)  # (T, S, 2)
    x = np.floor(np.mod(uv[..., 0], 1.0) * w).astype(np.int64).clip(0, w - 1)
    y = np.floor(np.mod(uv[..., 1], 1.0) * h).astype(np.int64).clip(0, h - 1)
    tri_mean = image[y, x].mean(axis=1)  # (T, 3)
    wsum = np.bincount(face, weights=weights, minlength=nfaces)
    out = np.empty((nfaces, 3))
    for c in range(3):
        out[:, c] = np.bincount(face, weights=weights * tri_mean[:, c], minlength=nfaces)
    with np.errstate(invalid="ignore", divide="ignore"):
        out /= wsum[:, None]
    # Faces of zero area: plain mean of their triangles' samples.
    zero = wsum <= 0
    if zero.any():
        cnt = np.bincount(face, minlength=nfaces)
        for c in range(3):
            out[zero, c] = (np.bincount(face, weights=tri_mean[:, c], minlength=nfaces)[zero] /
                            np.maximum(cnt[zero], 1))
    return out


def _uses_nodes(idblock) -> bool:
    # Blender 5.0 always uses nodes and deprecates the flag.
    return bpy.app.version >= (5, 0, 0) or bool(idblock.use_nodes)
