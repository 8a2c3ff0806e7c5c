"""Build the Cornell box of ``tests.scenes.cornell`` in Blender with bpy.

``build_cornell(scene=None)`` links one mesh object per part (``from_pydata``,
world-space vertices, identity transforms) into ``scene`` (default: the
context scene; pass a fresh scene, e.g. after
``bpy.ops.wm.read_factory_settings(use_empty=True)``), makes the Cornell camera
``scene.camera``, sets a black world, and returns ``{name: bpy object}`` (plus
``"camera"``) keyed by ``cornell.OBJECT_NAMES``.

Materials are Principled BSDF with Base Color = reflectance and Specular IOR
Level = 0, so that Cycles sees a pure Lambertian surface of albedo Base Color
(the radiosity model; with the default specular 0.5 Cycles would add a glossy
layer and darken the diffuse one by a few per cent).  The light has a black
base colour and Emission Color x Emission Strength = LIGHT_COLOR x
LIGHT_STRENGTH (radiance, both sides).

``configure_cycles_reference(scene, samples, seed)`` applies the settings used
for references: CPU, adaptive sampling and denoising off, clamps off, 64
bounces, light threshold 0.
"""
from __future__ import annotations

import bpy
import numpy as np
from mathutils import Matrix

try:
    from . import cornell
except ImportError:  # run as a plain script directory
    import cornell  # type: ignore


def _material(name, base, emission_color=None, strength=0.0):
    mat = bpy.data.materials.new(name)
    mat.use_nodes = True
    p = mat.node_tree.nodes.get("Principled BSDF")
    p.inputs["Base Color"].default_value = (*map(float, base), 1.0)
    p.inputs["Specular IOR Level"].default_value = 0.0
    p.inputs["Roughness"].default_value = 1.0
    p.inputs["Metallic"].default_value = 0.0
    if emission_color is not None:
        p.inputs["Emission Color"].default_value = (*map(float, emission_color), 1.0)
        p.inputs["Emission Strength"].default_value = float(strength)
    else:
        p.inputs["Emission Strength"].default_value = 0.0
    mat.diffuse_color = (*map(float, base), 1.0)
    return mat


def build_cornell(scene=None, grid=cornell.GRID, resolution=None):
    scene = scene or bpy.context.scene
    box = cornell.cornell_box(grid)
    coll = bpy.data.collections.new("Cornell")
    scene.collection.children.link(coll)

    mats = {}

    def mat_for(name, o):
        if name == "light":
            return _material("Cornell light", o["reflectance"], cornell.LIGHT_COLOR, cornell.LIGHT_STRENGTH)
        key = tuple(np.round(o["reflectance"], 6))
        if key not in mats:
            label = {tuple(np.round(cornell.WHITE, 6)): "white", tuple(np.round(cornell.RED, 6)): "red",
                     tuple(np.round(cornell.GREEN, 6)): "green"}.get(key, "diffuse")
            mats[key] = _material("Cornell " + label, o["reflectance"])
        return mats[key]

    out = {}
    for name in cornell.OBJECT_NAMES:
        o = box[name]
        me = bpy.data.meshes.new(name)
        me.from_pydata([tuple(map(float, v)) for v in o["vertices"]], [],
                       [tuple(map(int, f)) for f in o["faces"]])
        me.update()
        me.materials.append(mat_for(name, o))
        ob = bpy.data.objects.new(name, me)
        coll.objects.link(ob)
        out[name] = ob

    cam = box["camera"]
    cd = bpy.data.cameras.new("Cornell camera")
    cd.lens = cam["lens"]
    cd.sensor_width = cam["sensor_width"]
    cd.sensor_height = cam["sensor_height"]
    cd.sensor_fit = cam["sensor_fit"]
    cd.clip_start = cam["clip_start"]
    cob = bpy.data.objects.new("Cornell camera", cd)
    M = np.eye(4)
    M[:3, :3] = cam["rotation"]
    M[:3, 3] = cam["position"]
    cob.matrix_world = Matrix(M.tolist())
    coll.objects.link(cob)
    scene.camera = cob
    res = resolution or cam["resolution"]
    scene.render.resolution_x, scene.render.resolution_y = res
    scene.render.resolution_percentage = 100
    scene.render.pixel_aspect_x = scene.render.pixel_aspect_y = 1.0
    out["camera"] = cob

    world = scene.world or bpy.data.worlds.new("World")
    scene.world = world
    world.use_nodes = True
    bg = world.node_tree.nodes.get("Background")
    if bg is not None:
        bg.inputs["Color"].default_value = (0.0, 0.0, 0.0, 1.0)
        bg.inputs["Strength"].default_value = 0.0
    world.color = (0.0, 0.0, 0.0)
    bpy.context.view_layer.update()
    return out


def configure_cycles_reference(scene, samples=16384, seed=7):
    scene.render.engine = "CYCLES"
    cy = scene.cycles
    cy.device = "CPU"
    cy.samples = samples
    cy.seed = seed
    cy.use_adaptive_sampling = False
    cy.use_denoising = False
    cy.sample_clamp_direct = 0.0
    cy.sample_clamp_indirect = 0.0
    cy.max_bounces = 64
    cy.diffuse_bounces = 64
    cy.glossy_bounces = 64
    cy.transmission_bounces = 64
    cy.transparent_max_bounces = 64
    cy.light_sampling_threshold = 0.0
    return scene
