"""Build a ``BenchScene`` in bpy and bake it with Cycles to per-vertex values (run with the venv's python).

Materials are Principled BSDF with Base Color = reflectance, Specular IOR Level 0, Roughness 1
(pure Lambert, as tests/scenes/cornell_bpy.py), Emission Color x Strength = emitted radiance.
Cycles settings are those of the references (``configure_cycles_reference``: CPU, adaptive sampling
and denoising off, clamps off, light threshold 0) with the scene's bounce count.

``CyclesBaker(bs).bake(samples, seed)`` -> (per-vertex (N, 3) values of ``bs.quantity``, seconds of
``bpy.ops.object.bake``): COMBINED (all passes) or DIFFUSE with Direct + Indirect and no Color
(irradiance / pi), to a FLOAT_COLOR POINT attribute: Cycles evaluates every face corner at its vertex
and averages the corners of each vertex.
"""
from __future__ import annotations

import os
import sys
import time

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
if ROOT not in sys.path:
    sys.path.insert(0, ROOT)

import bpy  # noqa: E402
from mathutils import Matrix  # noqa: E402

from tests.scenes.cornell_bpy import configure_cycles_reference  # noqa: E402

ATTR = "bench"


def _material(name, base, emission):
    mat = bpy.data.materials.new(name)
    mat.use_nodes = True
    p = mat.node_tree.nodes.get("Principled BSDF")
    p.inputs["Base Color"].default_value = (*map(float, base), 1.0)
    p.inputs["Specular IOR Level"].default_value = 0.0
    p.inputs["Roughness"].default_value = 1.0
    p.inputs["Metallic"].default_value = 0.0
    e = np.asarray(emission, float)
    if e.max() > 0:
        p.inputs["Emission Color"].default_value = (*map(float, e / e.max()), 1.0)
        p.inputs["Emission Strength"].default_value = float(e.max())
    else:
        p.inputs["Emission Strength"].default_value = 0.0
    return mat


def _frame(direction):
    """World matrix rotation whose local -Z is ``direction``."""
    z = -np.asarray(direction, float)
    z /= np.linalg.norm(z)
    h = np.array([0.0, 0.0, 1.0]) if abs(z[2]) < 0.99 else np.array([1.0, 0.0, 0.0])
    x = np.cross(h, z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return np.stack([x, y, z], axis=1)


def build(bs):
    """A fresh empty Blender scene holding ``bs``; returns the mesh objects in ``bs.objects`` order."""
    from solver import SunLight

    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    obs = []
    for o in bs.objects:
        me = bpy.data.meshes.new(o.name)
        me.from_pydata([tuple(map(float, v)) for v in o.vertices], [], [tuple(map(int, f)) for f in o.faces])
        me.update()
        me.materials.append(_material(o.name, o.reflectance, o.emission))
        ob = bpy.data.objects.new(o.name, me)
        scene.collection.objects.link(ob)
        obs.append(ob)
    for k, lt in enumerate(bs.lights):
        if not isinstance(lt, SunLight):
            raise NotImplementedError(f"bench_cycles: light type {type(lt).__name__}")
        s = np.asarray(lt.strength, float)
        ld = bpy.data.lights.new(f"sun{k}", "SUN")
        ld.energy = float(s.max())
        ld.color = tuple(map(float, s / s.max()))
        ld.angle = float(lt.angle)
        lo = bpy.data.objects.new(f"sun{k}", ld)
        M = np.eye(4)
        M[:3, :3] = _frame(lt.direction)
        lo.matrix_world = Matrix(M.tolist())
        scene.collection.objects.link(lo)
    c = bs.camera
    cd = bpy.data.cameras.new("camera")
    cd.lens = c["lens"]
    cd.sensor_width, cd.sensor_height, cd.sensor_fit = c["sensor_width"], c["sensor_height"], c["sensor_fit"]
    cd.clip_start = c["clip_start"]
    co = bpy.data.objects.new("camera", cd)
    M = np.eye(4)
    M[:3, :3] = c["rotation"]
    M[:3, 3] = c["position"]
    co.matrix_world = Matrix(M.tolist())
    scene.collection.objects.link(co)
    scene.camera = co
    scene.render.resolution_x, scene.render.resolution_y = c["resolution"]
    scene.render.resolution_percentage = 100
    world = bpy.data.worlds.new("World")
    scene.world = world
    world.use_nodes = True
    bg = world.node_tree.nodes.get("Background")
    env = np.asarray(bs.environment, float)
    bg.inputs["Color"].default_value = (*map(float, env), 1.0)
    bg.inputs["Strength"].default_value = 1.0 if env.max() > 0 else 0.0
    world.color = tuple(map(float, env))
    for ob in obs:
        me = ob.data
        a = me.color_attributes.new(ATTR, "FLOAT_COLOR", "POINT")
        me.color_attributes.active_color = a
        me.attributes.active_color = a
    bpy.context.view_layer.update()
    return obs


class CyclesBaker:
    """``bake_objects``: indices into ``bs.objects`` to bake (default all); the rest only take part
    in the light transport, and ``bake`` returns the baked objects' vertices only, in order."""

    def __init__(self, bs, bake_objects=None):
        self.bs = bs
        obs = build(bs)
        self.objects = obs if bake_objects is None else [obs[k] for k in bake_objects]

    def bake(self, samples, seed):
        scene = bpy.context.scene
        configure_cycles_reference(scene, int(samples), int(seed))
        cy = scene.cycles
        b = self.bs.bounces
        cy.max_bounces = cy.diffuse_bounces = cy.glossy_bounces = cy.transmission_bounces = b
        cy.transparent_max_bounces = b
        vl = bpy.context.view_layer
        for ob in vl.objects:
            ob.select_set(False)
        for ob in self.objects:
            ob.select_set(True)
        vl.objects.active = self.objects[0]
        bk = scene.render.bake
        bk.target = "VERTEX_COLORS"
        bk.use_pass_direct = bk.use_pass_indirect = True
        bk.use_pass_color = False
        bk.use_pass_diffuse = bk.use_pass_glossy = bk.use_pass_transmission = bk.use_pass_emit = True
        kind = "COMBINED" if self.bs.quantity == "combined" else "DIFFUSE"
        t0 = time.perf_counter()
        bpy.ops.object.bake(type=kind, target="VERTEX_COLORS")
        dt = time.perf_counter() - t0
        out = []
        for ob in self.objects:
            a = ob.data.color_attributes[ATTR]
            buf = np.empty(len(a.data) * 4, np.float32)
            a.data.foreach_get("color", buf)
            out.append(buf.reshape(-1, 4)[:, :3].astype(np.float64))
        return np.concatenate(out), dt
