"""Blender lights and world -> solver lights / environment, with Blender's raw parameters.

The solver converts units as Cycles does; here only what Blender itself folds into a
light's power is applied: colour (x blackbody colour when "temperature" is on) and
exposure (power x 2^exposure).
"""
from __future__ import annotations

import bpy
import numpy as np

from .export import is_render_visible, render_visible_collections


def _color(light):
    c = np.array(light.color[:3], dtype=np.float64)
    if getattr(light, "use_temperature", False):
        c = c * np.array(light.temperature_color[:3], dtype=np.float64)
    return c * 2.0 ** float(getattr(light, "exposure", 0.0))


def _unit(v):
    v = np.asarray(v, dtype=np.float64)
    n = np.linalg.norm(v)
    return v / n if n > 0 else v


def export_lights(depsgraph, scene, view_layer, warn):
    from ..solver import AreaLight, PointLight, SpotLight, SunLight

    visible = render_visible_collections(scene, view_layer)
    out = []
    for inst in depsgraph.object_instances:
        obj = inst.object
        if obj.type != "LIGHT":
            continue
        if inst.is_instance:
            if obj.original.hide_render or (inst.parent is not None and not is_render_visible(inst.parent, visible)):
                continue
        elif not is_render_visible(obj, visible):
            continue
        light = obj.data
        m = np.array(inst.matrix_world, dtype=np.float64)
        pos = m[:3, 3].copy()
        down = _unit(-m[:3, 2])
        color = _color(light)
        if getattr(light, "normalize", True) is False:
            warn(f"light '{obj.name}': 'Normalize' is off; exported as if it were on")
        # Blender 4.0+: "Soft Falloff" (on by default) makes a point/spot a disk facing the receiver.
        soft = bool(getattr(light, "use_soft_falloff", True))
        if light.type == "POINT":
            out.append(PointLight(pos, color * light.energy, float(light.shadow_soft_size), soft_falloff=soft))
        elif light.type == "SPOT":
            out.append(SpotLight(pos, down, color * light.energy, float(light.shadow_soft_size),
                                 float(light.spot_size), float(light.spot_blend), soft_falloff=soft))
        elif light.type == "SUN":
            out.append(SunLight(down, color * light.energy, float(light.angle)))
        elif light.type == "AREA":
            sx = np.linalg.norm(m[:3, 0])
            sy = np.linalg.norm(m[:3, 1])
            size_y = light.size_y if light.shape in ("RECTANGLE", "ELLIPSE") else light.size
            if getattr(light, "spread", np.pi) < np.pi - 1e-6:
                warn(f"light '{obj.name}': area light spread below 180° is not modelled")
            axes = np.stack([_unit(m[:3, 0]), _unit(m[:3, 1]), down])
            out.append(AreaLight(pos, axes, color * light.energy, light.shape, float(light.size * sx),
                                 float(size_y * sy)))
        else:
            warn(f"light '{obj.name}': type {light.type} is not supported")
    return out


def export_world(scene, warn) -> np.ndarray:
    """Uniform environment radiance (3,): the world's Background colour x strength."""
    world = scene.world
    if world is None:
        return np.zeros(3)
    tree = world.node_tree if _uses_nodes(world) else None
    if tree is None:
        return np.array(world.color[:3], dtype=np.float64)
    outs = [n for n in tree.nodes if n.bl_idname == "ShaderNodeOutputWorld" and n.target in ("ALL", "CYCLES")]
    outs = [n for n in outs if n.is_active_output] or outs
    if not outs or not outs[0].inputs["Surface"].is_linked:
        return np.zeros(3)
    node = outs[0].inputs["Surface"].links[0].from_node
    if node.bl_idname != "ShaderNodeBackground":
        warn(f"world '{world.name}': surface is not a Background node; treated as black")
        return np.zeros(3)
    col, strength = node.inputs["Color"], node.inputs["Strength"]
    if col.is_linked:
        warn(f"world '{world.name}': background colour is linked (e.g. a texture); using its socket colour")
    if strength.is_linked:
        warn(f"world '{world.name}': background strength is linked; using its socket value")
    return np.array(col.default_value[:3], dtype=np.float64) * float(strength.default_value)


def _uses_nodes(idblock) -> bool:
    # Blender 5.0 always uses nodes and deprecates the flag.
    return bpy.app.version >= (5, 0, 0) or bool(idblock.use_nodes)
