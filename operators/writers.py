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
IMAGE_UV_KEY = "radiosity_bake_uv"  # JSON {object name: UV map} the image was baked through
FILES_KEY = "radiosity_bake_files"  # JSON list of the files written from the image


def image_name(object_name: str, attribute: str) -> str:
    return f"{object_name}_{attribute}"


def image_conflict(name: str, overwrite: bool) -> str | None:
    import bpy

    img = bpy.data.images.get(name)
    if overwrite or img is None or img.get(IMAGE_OWNER_KEY):
        return None
    return (f"an image '{name}' exists that Radiosity Bake did not create; "
            f"choose another attribute name or enable Overwrite")


def write_image(name: str, size, rgba: np.ndarray, uv_names=None):
    """Create or replace float image ``name`` (scene linear) with rgba (H, W, 4) and pack it.

    Alpha is 1 on baked and margin texels, 0 elsewhere. A same-name image is replaced only
    when it is ours or the caller checked Overwrite (image_conflict)."""
    import bpy

    w, h = size
    img = bpy.data.images.get(name)
    if img is None:
        img = bpy.data.images.new(name, w, h, alpha=True, float_buffer=True)
    elif (img.source != "GENERATED" or img.packed_file is not None or tuple(img.size) != (w, h)
          or not img.is_float):  # in place, so materials using the image keep it
        img.source = "GENERATED"  # drop a previous file / packed copy before new pixels go in
        img.generated_width, img.generated_height, img.use_generated_float = w, h, True
    img[IMAGE_OWNER_KEY] = True
    img[IMAGE_UV_KEY] = json.dumps(uv_names or {})
    img.pixels.foreach_set(np.ascontiguousarray(rgba, dtype=np.float32).ravel())
    img.file_format = "OPEN_EXR"
    img.pack()
    img.update()
    return img


EXTENSIONS = {"EXR_HALF": ".exr", "EXR_FULL": ".exr", "PNG": ".png"}


def file_conflict(path: str, overwrite: bool) -> str | None:
    """One-line error when ``path`` exists and no image of ours wrote it."""
    import os

    import bpy

    if overwrite or not os.path.exists(path):
        return None
    for img in bpy.data.images:
        if img.get(IMAGE_OWNER_KEY):
            try:
                if os.path.abspath(path) in json.loads(img.get(FILES_KEY, "[]")):
                    return None
            except (TypeError, ValueError):
                pass
    return f"file '{path}' exists and Radiosity Bake did not write it; choose another folder or enable Overwrite"


def save_image(scene, img, folder: str, fmt: str, overwrite: bool) -> str:
    """Save ``img`` as ``<folder>/<image name>.exr|.png``; returns the path.

    EXR: the float values as they are (half or full float). PNG: 8 bits with the scene's view
    transform, look, exposure and gamma applied, as a render is saved (so HDR values are tone
    mapped, not wrapped). The image stays packed in the .blend either way."""
    import os

    path = os.path.abspath(os.path.join(folder, img.name + EXTENSIONS[fmt]))
    msg = file_conflict(path, overwrite)
    if msg:
        raise FileExistsError(msg)
    os.makedirs(os.path.dirname(path), exist_ok=True)
    settings = scene.render.image_settings
    keep = (settings.file_format, settings.color_mode, settings.color_depth)
    exr_codec = settings.exr_codec
    try:
        if fmt == "PNG":
            settings.file_format = "PNG"
            settings.color_mode = "RGBA"
            settings.color_depth = "8"
        else:
            settings.file_format = "OPEN_EXR"
            settings.color_mode = "RGBA"
            settings.color_depth = "16" if fmt == "EXR_HALF" else "32"
            settings.exr_codec = "ZIP"
        img.save_render(path, scene=scene)
    finally:
        settings.file_format = keep[0]
        for attr, value in (("color_mode", keep[1]), ("color_depth", keep[2]), ("exr_codec", exr_codec)):
            try:
                setattr(settings, attr, value)
            except TypeError:  # not offered by the restored format
                pass
    files = json.loads(img.get(FILES_KEY, "[]"))
    if path not in files:
        files.append(path)
    img[FILES_KEY] = json.dumps(files)
    return path
