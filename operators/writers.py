"""Bake writers: colour attributes on meshes (main thread only, foreach_set).

Attributes this add-on creates are listed (JSON) in the mesh's custom property
``OWNER_KEY``, so a re-bake replaces only those; an attribute of the same name
that is not ours is an error unless the user asks to overwrite it.
"""
from __future__ import annotations

import json

import numpy as np

OWNER_KEY = "radiosity_bake_attributes"


def owned(mesh) -> list[str]:
    try:
        return list(json.loads(mesh.get(OWNER_KEY, "[]")))
    except (TypeError, ValueError):
        return []


def conflict(mesh, name: str, overwrite: bool) -> str | None:
    """One-line error when writing ``name`` on ``mesh`` would replace data that is not ours."""
    if overwrite or name in owned(mesh) or mesh.attributes.get(name) is None:
        return None
    return (f"mesh '{mesh.name}' already has an attribute '{name}' that Radiosity Bake did not create; "
            f"choose another name or enable Overwrite")


def to_domain(corner_values: np.ndarray, corner_vertex: np.ndarray, num_vertices: int, domain: str):
    """(L, 3) corner values -> (N, 3) for the domain; POINT = mean of each vertex's corners (as Cycles)."""
    if domain == "CORNER":
        return corner_values
    count = np.bincount(corner_vertex, minlength=num_vertices).astype(np.float64)
    out = np.zeros((num_vertices, 3))
    for c in range(3):
        out[:, c] = np.bincount(corner_vertex, weights=corner_values[:, c], minlength=num_vertices)
    return out / np.maximum(count, 1)[:, None]


def write_color_attribute(mesh, name: str, domain: str, values: np.ndarray):
    """Create or replace FLOAT_COLOR ``name`` on ``mesh`` with (N, 3) scene-linear values; make it active."""
    existing = mesh.attributes.get(name)
    if existing is not None:
        mesh.attributes.remove(existing)
    attr = mesh.color_attributes.new(name=name, type="FLOAT_COLOR", domain=domain)
    rgba = np.ones((len(values), 4), dtype=np.float32)
    rgba[:, :3] = values
    attr.data.foreach_set("color", rgba.ravel())
    colors = mesh.color_attributes
    colors.active_color = attr
    for i, a in enumerate(colors):
        if a.name == name:
            colors.render_color_index = i
            break
    names = owned(mesh)
    if name not in names:
        names.append(name)
    mesh[OWNER_KEY] = json.dumps(names)
    mesh.update()
    return attr


IMAGE_OWNER_KEY = "radiosity_bake_image"


def image_name(object_name: str, attribute: str) -> str:
    return f"{object_name}_{attribute}"


def image_conflict(name: str, overwrite: bool) -> str | None:
    import bpy

    img = bpy.data.images.get(name)
    if overwrite or img is None or img.get(IMAGE_OWNER_KEY):
        return None
    return (f"an image '{name}' exists that Radiosity Bake did not create; "
            f"choose another attribute name or enable Overwrite")


def write_image(name: str, size, values: np.ndarray, pixels: np.ndarray, margin: int):
    """Create or replace float image ``name`` (scene linear) with (N, 3) values at flat texel indices.

    Texels no UV triangle covers stay transparent black, except ``margin`` rings around the
    baked ones. The image is packed, so it is saved with the .blend file.
    """
    import bpy

    from . import texels

    w, h = size
    img = bpy.data.images.get(name)
    if img is not None and (tuple(img.size) != (w, h) or not img.is_float):
        bpy.data.images.remove(img)
        img = None
    if img is None:
        img = bpy.data.images.new(name, w, h, alpha=True, float_buffer=True)
    img[IMAGE_OWNER_KEY] = True
    rgb = np.zeros((h * w, 3))
    filled = np.zeros(h * w, dtype=bool)
    rgb[pixels] = values
    filled[pixels] = True
    rgb, filled = texels.fill_margin(rgb.reshape(h, w, 3), filled.reshape(h, w), margin)
    rgba = np.zeros((h, w, 4), dtype=np.float32)
    rgba[..., :3] = rgb
    rgba[..., 3] = filled
    img.pixels.foreach_set(rgba.ravel())
    img.file_format = "OPEN_EXR"
    img.pack()
    img.update()
    return img
