"""Cycles references for Blender's light units (run with the bpy venv python).

For every light type a 20x20-quad plane (Diffuse BSDF, albedo 0.8, nothing
else in the scene) is lit by one light and baked with Cycles to POINT-domain
FLOAT_COLOR attributes:

* ``lighting``: DIFFUSE bake, Direct + Indirect, no Color = irradiance / pi
* ``combined``: COMBINED bake (all passes) = albedo * irradiance / pi (+ emission)

Each case is compared with the closed form / quadrature model documented in
docs/cycles-units.md (``analytic_lighting`` below) and the deviation printed.

    python tests/references/make_light_references.py            # all references
    python tests/references/make_light_references.py --only spot --samples 1024
    python tests/references/make_light_references.py --experiments   # extra checks, no files

Files: tests/data/lights/<name>.npz with ``positions`` (V,3) world,
``normals`` (V,3), ``lighting`` (V,3), ``combined`` (V,3), ``params`` (JSON str).
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
OUT_DIR = os.path.join(ROOT, "tests", "data", "lights")

ALBEDO = 0.8
PLANE_N = 20
PLANE_SIZE = 4.0


# --------------------------------------------------------------------------- geometry helpers


def frame_from_direction(d, up_hint=(0.0, 0.0, 1.0)):
    """Rotation (3x3, columns = local x, y, z in world) whose local -Z is ``d``."""
    d = np.asarray(d, float)
    d = d / np.linalg.norm(d)
    z = -d
    h = np.asarray(up_hint, float)
    if abs(np.dot(h, z)) > 0.99:
        h = np.array([1.0, 0.0, 0.0])
    x = np.cross(h, z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return np.stack([x, y, z], axis=1)


def plane_grid(n=PLANE_N, size=PLANE_SIZE, center=(0.0, 0.0, 0.0)):
    t = np.linspace(-size / 2, size / 2, n + 1)
    X, Y = np.meshgrid(t, t, indexing="xy")
    verts = np.stack([X.ravel(), Y.ravel(), np.zeros(X.size)], axis=1) + np.asarray(center)
    faces = []
    for j in range(n):
        for i in range(n):
            a = j * (n + 1) + i
            faces.append((a, a + 1, a + n + 2, a + n + 1))  # CCW seen from +Z
    return verts, np.array(faces)


# --------------------------------------------------------------------------- light cases

# Every case: the light as Blender sees it. "direction" is the world direction of
# the light's local -Z (where spot/sun/area lights point), "axes" columns are the
# light's local x, y, z in world space.

def _case(name, **kw):
    kw["name"] = name
    return kw


def cases():
    c = []
    c.append(_case("point", type="POINT", position=[0.6, -0.4, 0.9], color=[1.0, 0.9, 0.7],
                   power=800.0, radius=0.5, use_soft_falloff=True))
    # Same light with Soft Falloff off: Cycles treats it as a uniformly emitting sphere.
    c.append(_case("point_hard", type="POINT", position=[0.6, -0.4, 0.9], color=[1.0, 0.9, 0.7],
                   power=800.0, radius=0.5, use_soft_falloff=False))
    c.append(_case("spot", type="SPOT", position=[-1.2, 0.5, 1.5], direction=[0.45, -0.2, -0.87],
                   color=[0.9, 1.0, 0.8], power=1500.0, radius=0.25, spot_size=math.radians(70.0),
                   spot_blend=0.4, use_soft_falloff=True))
    c.append(_case("sun", type="SUN", direction=[0.5, 0.3, -0.6], color=[1.0, 0.95, 0.9],
                   strength=3.0, angle=math.radians(11.0)))
    c.append(_case("area_square", type="AREA", shape="SQUARE", position=[0.3, 0.4, 1.1],
                   direction=[-0.3, 0.25, -0.9], color=[1.0, 1.0, 1.0], power=400.0,
                   size_x=1.2, size_y=1.2))
    c.append(_case("area_disk", type="AREA", shape="DISK", position=[-0.5, 0.2, 1.0],
                   direction=[0.35, 0.1, -0.9], color=[0.8, 0.9, 1.0], power=400.0,
                   size_x=1.0, size_y=1.0))
    c.append(_case("area_rectangle", type="AREA", shape="RECTANGLE", position=[0.2, -0.3, 1.2],
                   direction=[0.2, 0.4, -0.9], color=[1.0, 0.8, 0.6], power=500.0,
                   size_x=1.6, size_y=0.5))
    c.append(_case("area_ellipse", type="AREA", shape="ELLIPSE", position=[0.4, 0.3, 0.9],
                   direction=[-0.4, -0.2, -0.9], color=[0.7, 1.0, 0.9], power=300.0,
                   size_x=1.4, size_y=0.6))
    c.append(_case("world", type="WORLD", color=[0.4, 0.5, 0.7], strength=1.5))
    # A quad emitter whose face normal points AWAY from the plane (+Z, tilted):
    # it still lights the plane because a mesh emits from both sides.
    c.append(_case("mesh_emitter", type="MESH", color=[1.0, 0.8, 0.5], strength=4.0,
                   quad=_emitter_quad().tolist()))
    for k in c:
        if "direction" in k:
            d = np.asarray(k["direction"], float)
            k["direction"] = (d / np.linalg.norm(d)).tolist()
            k["axes"] = frame_from_direction(d).T.tolist()  # rows: x, y, z axis (world)
        k["albedo"] = ALBEDO
    return c


def _by_name(name):
    return next(k for k in cases() if k["name"] == name)


def _emitter_quad():
    # 0.8 x 0.6 quad centred at (-0.3, 0.2, 1.0), tilted ~25 deg about x;
    # vertex order gives a normal pointing up (away from the plane).
    R = np.array([[1, 0, 0], [0, math.cos(0.44), -math.sin(0.44)], [0, math.sin(0.44), math.cos(0.44)]])
    q = np.array([[-0.4, -0.3, 0.0], [0.4, -0.3, 0.0], [0.4, 0.3, 0.0], [-0.4, 0.3, 0.0]])
    return q @ R.T + np.array([-0.3, 0.2, 1.0])


# --------------------------------------------------------------------------- analytic model
# These are the formulas written up in docs/cycles-units.md.


def _gl(n, a, b):
    x, w = np.polynomial.legendre.leggauss(n)
    return 0.5 * (b - a) * x + 0.5 * (b + a), 0.5 * (b - a) * w


def cone_irradiance(P, N, axis_dirs, cos_half, radiance_fn, n_t=96, n_p=192):
    """E = int_cone L(w) max(0, N.w) dw over a cone of directions (half-angle acos(cos_half))
    around axis_dirs (per point, unit, pointing from P to the light)."""
    mu, wmu = _gl(n_t, cos_half, 1.0)  # cos theta, uniform in solid angle
    phi = (np.arange(n_p) + 0.5) * 2 * np.pi / n_p
    wphi = 2 * np.pi / n_p
    E = np.zeros(len(P))
    for i in range(len(P)):
        a = axis_dirs[i]
        t1 = np.cross(a, [1.0, 0, 0]) if abs(a[0]) < 0.9 else np.cross(a, [0, 1.0, 0])
        t1 /= np.linalg.norm(t1)
        t2 = np.cross(a, t1)
        st = np.sqrt(np.maximum(0.0, 1 - mu**2))[:, None]
        w = (mu[:, None, None] * a + st[..., None] * (np.cos(phi)[None, :, None] * t1 + np.sin(phi)[None, :, None] * t2))
        cosn = np.maximum(0.0, w @ N[i])
        L = radiance_fn(i, w)
        E[i] = np.sum(wmu[:, None] * wphi * cosn * L)
    return E


def area_irradiance(P, N, center, ax_u, ax_v, len_u, len_v, ellipse, one_sided_normal=None, n=64):
    """E / L for a uniformly emitting planar patch: int cos_l * max(0, cos_r) / t^2 dA.
    one_sided_normal: emission normal (only that side emits), else both sides."""
    if ellipse:
        rho, wr = _gl(n, 0.0, 1.0)
        m = 2 * n
        phi = (np.arange(m) + 0.5) * 2 * np.pi / m
        R, F = np.meshgrid(rho, phi, indexing="ij")
        W = (wr[:, None] * (2 * np.pi / m)) * R * (len_u / 2) * (len_v / 2)
        su = (R * np.cos(F) * len_u / 2).ravel()
        sv = (R * np.sin(F) * len_v / 2).ravel()
    else:
        u, wu = _gl(n, -len_u / 2, len_u / 2)
        v, wv = _gl(n, -len_v / 2, len_v / 2)
        U, Vv = np.meshgrid(u, v, indexing="ij")
        W = wu[:, None] * wv[None, :]
        su, sv = U.ravel(), Vv.ravel()
    W = W.ravel()
    S = center + su[:, None] * ax_u + sv[:, None] * ax_v
    nl = np.cross(ax_u, ax_v)
    nl /= np.linalg.norm(nl)
    E = np.zeros(len(P))
    for i in range(len(P)):
        d = S - P[i]
        t2 = np.einsum("ij,ij->i", d, d)
        t = np.sqrt(t2)
        w = d / t[:, None]
        cr = np.maximum(0.0, w @ N[i])
        cl = -(w @ nl)
        if one_sided_normal is not None:
            cl = np.maximum(0.0, -(w @ one_sided_normal))
        else:
            cl = np.abs(cl)
        E[i] = np.sum(W * cl * cr / t2)
    return E


def smoothstep(x):
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3 - 2 * x)


def analytic_irradiance(k, P, N, sphere=None):
    """Irradiance E (V,) per unit colour, i.e. multiply by k['color'] for RGB."""
    t = k["type"]
    if t in ("POINT", "SPOT"):
        c = np.asarray(k["position"])
        r = k["radius"]
        power = k["power"]
        is_sphere = (not k.get("use_soft_falloff", True)) if sphere is None else sphere
        d = c - P
        dist = np.linalg.norm(d, axis=1)
        a = d / dist[:, None]
        if r == 0:
            I = power / (4 * np.pi)
            cosn = np.maximum(0.0, np.einsum("ij,ij->i", a, N))
            att = np.ones(len(P))
            if t == "SPOT":
                att = spot_atten(k, -a)
            return I * att * cosn / dist**2
        L = power / (4 * np.pi**2 * r * r)  # radiance of the sphere / disk
        if is_sphere:
            cos_half = np.sqrt(np.maximum(0.0, 1 - (r / dist) ** 2))
        else:  # disk of radius r facing the shading point
            cos_half = dist / np.sqrt(dist**2 + r * r)
        out = np.zeros(len(P))
        for i in range(len(P)):
            if t == "SPOT":
                fn = lambda _i, w: L * spot_atten(k, -w.reshape(-1, 3)).reshape(w.shape[:-1])
            else:
                fn = lambda _i, w: L
            out[i] = cone_irradiance(P[i:i + 1], N[i:i + 1], a[i:i + 1], cos_half[i], fn)[0]
        return out
    if t == "SUN":
        S = k["strength"]
        half = k["angle"] / 2
        to_sun = -np.asarray(k["direction"])
        if half == 0:
            return S * np.maximum(0.0, N @ to_sun)
        L = S / (np.pi * math.sin(half) ** 2)
        return cone_irradiance(P, N, np.tile(to_sun, (len(P), 1)), math.cos(half), lambda _i, w: L)
    if t == "AREA":
        ax = np.asarray(k["axes"])
        ellipse = k["shape"] in ("DISK", "ELLIPSE")
        sx = k["size_x"]
        sy = k["size_y"] if k["shape"] in ("RECTANGLE", "ELLIPSE") else sx
        area = sx * sy * (np.pi / 4 if ellipse else 1.0)
        L = k["power"] / (np.pi * area)
        emit_n = np.asarray(k["direction"])  # local -Z
        return L * area_irradiance(P, N, np.asarray(k["position"]), ax[0], ax[1], sx, sy, ellipse,
                                   one_sided_normal=emit_n)
    if t == "WORLD":
        return np.full(len(P), np.pi * k["strength"])
    if t == "MESH":
        q = np.asarray(k["quad"])
        center = q.mean(axis=0)
        eu = q[1] - q[0]
        ev = q[3] - q[0]
        lu, lv = np.linalg.norm(eu), np.linalg.norm(ev)
        return k["strength"] * area_irradiance(P, N, center, eu / lu, ev / lv, lu, lv, False, None)
    raise ValueError(t)


def spot_atten(k, dirs_from_light):
    """Cycles spot cone: smoothstep((cos(phi) - cos(size/2)) / ((1 - cos(size/2)) * blend)),
    phi = angle between the spot axis and the direction light->shading point."""
    axis = np.asarray(k["direction"])
    cosphi = dirs_from_light @ axis
    ch = math.cos(k["spot_size"] / 2)
    blend = k["spot_blend"]
    if blend <= 0:
        return (cosphi > ch).astype(float)
    return smoothstep((cosphi - ch) / ((1 - ch) * blend))


# --------------------------------------------------------------------------- bpy side


def reset_scene(samples, seed):
    import bpy

    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    scene.render.engine = "CYCLES"
    cy = scene.cycles
    cy.device = "CPU"
    cy.samples = samples
    cy.use_adaptive_sampling = False
    cy.use_denoising = False
    cy.seed = seed
    cy.sample_clamp_direct = 0.0
    cy.sample_clamp_indirect = 0.0
    cy.max_bounces = 64
    cy.diffuse_bounces = 64
    cy.glossy_bounces = 64
    cy.transmission_bounces = 64
    cy.transparent_max_bounces = 64
    cy.light_sampling_threshold = 0.0
    cy.caustics_reflective = True
    cy.caustics_refractive = True
    cy.blur_glossy = 0.0
    world = bpy.data.worlds.new("World")
    scene.world = world
    world.use_nodes = True
    bg = world.node_tree.nodes["Background"]
    bg.inputs["Color"].default_value = (0.0, 0.0, 0.0, 1.0)
    bg.inputs["Strength"].default_value = 0.0
    return scene


def mesh_object(name, verts, faces, material):
    import bpy

    me = bpy.data.meshes.new(name)
    me.from_pydata([tuple(map(float, v)) for v in verts], [], [tuple(map(int, f)) for f in faces])
    me.update()
    me.materials.append(material)
    ob = bpy.data.objects.new(name, me)
    bpy.context.scene.collection.objects.link(ob)
    return ob


def diffuse_material(name, albedo):
    import bpy

    mat = bpy.data.materials.new(name)
    mat.use_nodes = True
    nt = mat.node_tree
    nt.nodes.clear()
    out = nt.nodes.new("ShaderNodeOutputMaterial")
    dif = nt.nodes.new("ShaderNodeBsdfDiffuse")
    dif.inputs["Color"].default_value = (albedo, albedo, albedo, 1.0)
    dif.inputs["Roughness"].default_value = 0.0
    nt.links.new(dif.outputs["BSDF"], out.inputs["Surface"])
    return mat


def emission_material(name, color, strength):
    """Principled BSDF, black base colour (reflects nothing), emission colour x strength."""
    import bpy

    mat = bpy.data.materials.new(name)
    mat.use_nodes = True
    p = mat.node_tree.nodes["Principled BSDF"]
    p.inputs["Base Color"].default_value = (0.0, 0.0, 0.0, 1.0)
    p.inputs["Specular IOR Level"].default_value = 0.0
    p.inputs["Emission Color"].default_value = (*color, 1.0)
    p.inputs["Emission Strength"].default_value = strength
    return mat


def add_light(k):
    import bpy
    from mathutils import Matrix

    scene = bpy.context.scene
    t = k["type"]
    if t == "WORLD":
        bg = scene.world.node_tree.nodes["Background"]
        bg.inputs["Color"].default_value = (*k["color"], 1.0)
        bg.inputs["Strength"].default_value = k["strength"]
        return None
    if t == "MESH":
        return mesh_object("Emitter", k["quad"], [(0, 1, 2, 3)], emission_material("Emit", k["color"], k["strength"]))
    ld = bpy.data.lights.new(k["name"], t)
    ld.color = k["color"]
    if t == "SUN":
        ld.energy = k["strength"]
        ld.angle = k["angle"]
    else:
        ld.energy = k["power"]
    if t in ("POINT", "SPOT"):
        ld.shadow_soft_size = k["radius"]
        ld.use_soft_falloff = k.get("use_soft_falloff", True)
    if t == "SPOT":
        ld.spot_size = k["spot_size"]
        ld.spot_blend = k["spot_blend"]
    if t == "AREA":
        ld.shape = k["shape"]
        ld.size = k["size_x"]
        ld.size_y = k["size_y"]
    ob = bpy.data.objects.new(k["name"], ld)
    scene.collection.objects.link(ob)
    M = np.eye(4)
    if "axes" in k:
        M[:3, :3] = np.asarray(k["axes"]).T
    if "position" in k:
        M[:3, 3] = k["position"]
    ob.matrix_world = Matrix(M.tolist())
    return ob


def bake_vertex_colors(objects, bake_type, pass_filter=None, attr_name=None):
    """Bake into a new POINT-domain FLOAT_COLOR attribute on each object; returns {name: (V,3)}."""
    import bpy

    scene = bpy.context.scene
    view_layer = bpy.context.view_layer
    attr_name = attr_name or ("bake_" + bake_type.lower())
    for ob in objects:
        me = ob.data
        if attr_name not in me.color_attributes:
            me.color_attributes.new(attr_name, "FLOAT_COLOR", "POINT")
        a = me.color_attributes[attr_name]
        me.color_attributes.active_color = a
        me.attributes.active_color = a
    view_layer.update()
    for ob in view_layer.objects:
        ob.select_set(False)
    for ob in objects:
        ob.select_set(True)
    view_layer.objects.active = objects[0]
    bake = scene.render.bake
    bake.target = "VERTEX_COLORS"
    bake.use_pass_direct = True
    bake.use_pass_indirect = True
    bake.use_pass_color = False
    bake.use_pass_diffuse = bake.use_pass_glossy = bake.use_pass_transmission = bake.use_pass_emit = True
    if pass_filter is not None:
        bake.use_pass_direct = "DIRECT" in pass_filter
        bake.use_pass_indirect = "INDIRECT" in pass_filter
    t0 = time.time()
    bpy.ops.object.bake(type=bake_type, target="VERTEX_COLORS")
    dt = time.time() - t0
    out = {}
    for ob in objects:
        a = ob.data.color_attributes[attr_name]
        buf = np.empty(len(a.data) * 4, np.float32)
        a.data.foreach_get("color", buf)
        out[ob.name] = buf.reshape(-1, 4)[:, :3].astype(np.float64)
    return out, dt


def world_positions_normals(ob):
    me = ob.data
    V = len(me.vertices)
    co = np.empty(V * 3)
    me.vertices.foreach_get("co", co)
    nrm = np.empty(V * 3)
    me.vertices.foreach_get("normal", nrm)
    M = np.array(ob.matrix_world)
    co = co.reshape(-1, 3) @ M[:3, :3].T + M[:3, 3]
    Nm = np.linalg.inv(M[:3, :3]).T
    nrm = nrm.reshape(-1, 3) @ Nm.T
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    return co, nrm


def run_case(k, samples, seed, lighting_filter=("DIRECT", "INDIRECT"), combined=True):
    reset_scene(samples, seed)
    verts, faces = plane_grid()
    plane = mesh_object("Plane", verts, faces, diffuse_material("White", ALBEDO))
    add_light(k)
    P, N = world_positions_normals(plane)
    lit, dt = bake_vertex_colors([plane], "DIFFUSE", lighting_filter, "lighting")
    res = {"positions": P, "normals": N, "lighting": lit["Plane"], "bake_seconds": dt}
    if combined:
        comb, dt2 = bake_vertex_colors([plane], "COMBINED", None, "combined")
        res["combined"] = comb["Plane"]
        res["bake_seconds"] += dt2
    return res


def compare(name, ref, model, floor_frac=0.02):
    """Relative deviation over vertices whose model value exceeds floor_frac * max."""
    ref = np.asarray(ref, float)
    model = np.asarray(model, float)
    m = model > floor_frac * model.max()
    rel = (ref[m] - model[m]) / model[m]
    absdev = np.abs(ref[~m] - model[~m]).max() / model.max() if (~m).any() else 0.0
    s = (f"{name:28s} n={m.sum():4d} mean={rel.mean()*100:+.3f}% rms={np.sqrt(np.mean(rel**2))*100:.3f}% "
         f"max={np.abs(rel).max()*100:.3f}%  (dark verts: max |dev|/max = {absdev*100:.3f}%)")
    print(s, flush=True)
    return s


def model_rgb(k, P, N, **kw):
    E = analytic_irradiance(k, P, N, **kw)
    return E[:, None] / np.pi * np.asarray(k["color"])[None, :]


def write_reference(k, res, samples, seed):
    os.makedirs(OUT_DIR, exist_ok=True)
    params = dict(k)
    params.update(samples=samples, seed=seed, plane_quads=[PLANE_N, PLANE_N], plane_size=PLANE_SIZE,
                  lighting="DIFFUSE bake, Direct+Indirect, no Color: irradiance/pi (RGB)",
                  combined="COMBINED bake, all passes: albedo*irradiance/pi + emission",
                  bsdf="Diffuse BSDF (Lambert, roughness 0)", blender="5.0.1")
    path = os.path.join(OUT_DIR, k["name"] + ".npz")
    np.savez_compressed(path, positions=res["positions"].astype(np.float32),
                        normals=res["normals"].astype(np.float32),
                        lighting=res["lighting"].astype(np.float32),
                        combined=res["combined"].astype(np.float32),
                        params=np.array(json.dumps(params)))
    print("wrote", path, os.path.getsize(path), "bytes", flush=True)


# --------------------------------------------------------------------------- discriminating experiments


def experiments(samples=4096, seed=11):
    """Checks that pin each formula against its plausible alternatives (printed, no files)."""
    import copy

    def run(k, **kw):
        r = run_case(k, samples, seed, **kw)
        return r, r["positions"], r["normals"]

    print("== point, soft falloff ON (Blender default): disk facing the point, E = P cos/(4 pi (d^2+r^2))")
    k = dict(_by_name("point"))
    r, P, N = run(k)
    compare("soft: disk model", r["lighting"], model_rgb(k, P, N, sphere=False))
    compare("soft: sphere model", r["lighting"], model_rgb(k, P, N, sphere=True))
    d2 = np.sum((np.asarray(k["position"]) - P) ** 2, axis=1)
    cos = np.einsum("ij,ij->i", (np.asarray(k["position"]) - P) / np.sqrt(d2)[:, None], N)
    closed = (k["power"] * np.maximum(cos, 0) / (4 * np.pi * (d2 + k["radius"] ** 2)))[:, None] / np.pi * np.asarray(k["color"])
    compare("soft: closed form", r["lighting"], closed)
    compare("soft: DIRECT only vs D+I", run_case(k, samples, seed + 1, lighting_filter=("DIRECT",), combined=False)["lighting"], closed)

    print("== point, soft falloff OFF: uniform sphere, E = P cos/(4 pi d^2) while above the horizon")
    k2 = dict(k, use_soft_falloff=False)
    r, P, N = run(k2)
    compare("hard: sphere model", r["lighting"], model_rgb(k2, P, N, sphere=True))
    compare("hard: disk model", r["lighting"], model_rgb(k2, P, N, sphere=False))

    print("== point straddling the horizon (centre 0.3 m above the plane's level, r = 0.5, beside the plane)")
    for soft in (False, True):
        k3 = dict(k, position=[-2.75, 0.3, 0.3], radius=0.5, use_soft_falloff=soft)
        r, P, N = run(k3)
        compare(f"grazing soft={soft}: sphere model", r["lighting"], model_rgb(k3, P, N, sphere=True))
        compare(f"grazing soft={soft}: disk model", r["lighting"], model_rgb(k3, P, N, sphere=False))

    print("== point radius 0: I = P/(4 pi)")
    k4 = dict(k, radius=0.0)
    r, P, N = run(k4)
    compare("r=0 point", r["lighting"], model_rgb(k4, P, N))

    print("== spot: smoothstep in cosine space, per direction from the light's surface")
    ks = dict(_by_name("spot"))
    r, P, N = run(ks)
    a = P - np.asarray(ks["position"])
    a /= np.linalg.norm(a, axis=1, keepdims=True)
    ch = math.cos(ks["spot_size"] / 2)
    cphi = a @ np.asarray(ks["direction"])
    zone = (cphi > ch) & (cphi < ch + (1 - ch) * ks["spot_blend"])
    print(f"  vertices in the blend zone: {zone.sum()} of {len(P)}, outside the cone: {(cphi <= ch).sum()}")
    compare("spot soft: disk model", r["lighting"], model_rgb(ks, P, N, sphere=False))
    compare("spot soft: sphere model", r["lighting"], model_rgb(ks, P, N, sphere=True))
    m = model_rgb(ks, P, N, sphere=False)
    compare("spot blend zone only", r["lighting"][zone], m[zone], floor_frac=0.0)
    # alternatives: attenuation from the centre direction only, smoothstep in angle
    d2 = np.sum((np.asarray(ks["position"]) - P) ** 2, axis=1)
    cos = np.maximum(0, np.einsum("ij,ij->i", -a, N))
    base = ks["power"] * cos / (4 * np.pi * (d2 + ks["radius"] ** 2)) / np.pi
    compare("alt: centre-direction atten", r["lighting"][:, 0], base * spot_atten(ks, a) * ks["color"][0])
    ang = np.arccos(np.clip(cphi, -1, 1))
    half = ks["spot_size"] / 2
    alt = smoothstep((half - ang) / (half * ks["spot_blend"]))
    compare("alt: smoothstep in angle", r["lighting"][:, 0], base * alt * ks["color"][0])
    ks2 = dict(ks, use_soft_falloff=False)
    r, P, N = run(ks2)
    compare("spot hard: sphere model", r["lighting"], model_rgb(ks2, P, N, sphere=True))
    ks3 = dict(ks, radius=0.0)
    r, P, N = run(ks3)
    compare("spot r=0", r["lighting"], model_rgb(ks3, P, N))

    print("== sun: radiance S/(pi sin^2(angle/2)) over the cone; E(normal) = S")
    ku = dict(_by_name("sun"))
    for elev_deg in (40.0, 3.0):
        e = math.radians(elev_deg)
        d = [-math.cos(e) * 0.8, -math.cos(e) * 0.6, -math.sin(e)]
        kk = dict(ku, direction=d, axes=frame_from_direction(d).T.tolist())
        r, P, N = run(kk, combined=False)
        naive = (kk["strength"] * max(0.0, math.sin(e)) / np.pi) * np.asarray(kk["color"])[None, :] * np.ones((len(P), 1))
        compare(f"sun elev {elev_deg}: cone model", r["lighting"], model_rgb(kk, P, N))
        compare(f"sun elev {elev_deg}: S cos(theta)", r["lighting"], naive)
    kk = dict(ku, angle=0.0)
    r, P, N = run(kk, combined=False)
    compare("sun angle 0", r["lighting"], model_rgb(kk, P, N))

    print("== area: one-sided; L = P/(pi A)")
    ka = dict(_by_name("area_square"))
    d = -np.asarray(ka["direction"])
    kb = dict(ka, direction=d.tolist(), axes=frame_from_direction(d).T.tolist())
    r, P, N = run(kb, combined=False)
    print(f"  area light facing away: max lighting = {r['lighting'].max():.3e}")
    for shape in ("SQUARE", "DISK"):
        kg = dict(ka, shape=shape, position=[-2.2, 0.0, 0.25], size_x=0.8, size_y=0.8)
        dd = [1.0, 0.0, -0.5]
        kg.update(direction=(np.array(dd) / np.linalg.norm(dd)).tolist(), axes=frame_from_direction(dd).T.tolist())
        r, P, N = run(kg, combined=False)
        compare(f"area {shape} low/grazing", r["lighting"], model_rgb(kg, P, N))
    print("== mesh emitter: both sides, emission strength = radiance")
    km = dict(_by_name("mesh_emitter"))
    r1, P, N = run(km)
    q = np.asarray(km["quad"])[::-1].tolist()
    r2, _, _ = run(dict(km, quad=q))
    compare("emitter normal away (model)", r1["lighting"], model_rgb(km, P, N))
    compare("emitter normal toward (model)", r2["lighting"], model_rgb(km, P, N))
    # emitter's own COMBINED value = emission radiance
    import bpy
    em = bpy.data.objects["Emitter"]
    comb, _ = bake_vertex_colors([em], "COMBINED", None, "em_combined")
    print("  emitter COMBINED bake:", comb["Emitter"].mean(axis=0), "expected", np.asarray(km["color"]) * km["strength"])
    dif, _ = bake_vertex_colors([em], "DIFFUSE", None, "em_diffuse")
    print("  emitter DIFFUSE bake (black base):", dif["Emitter"].mean(axis=0))
    emit_only, _ = bake_vertex_colors([em], "EMIT", None, "em_emit")
    print("  emitter EMIT bake:", emit_only["Emitter"].mean(axis=0))

    print("== COMBINED on a grey plane lit by the sun: albedo * E/pi")
    r, P, N = run(dict(_by_name("sun")))
    compare("combined / lighting", r["combined"], ALBEDO * r["lighting"])


def experiments_alternatives(samples=4096, seed=13):
    """Second batch: alternatives that the first batch could not exclude cleanly."""
    print("== spot r=0: smoothstep in cosine space vs in angle")
    ks = dict(_by_name("spot"), radius=0.0)
    r = run_case(ks, samples, seed, combined=False)
    P, N = r["positions"], r["normals"]
    a = P - np.asarray(ks["position"])
    dist = np.linalg.norm(a, axis=1)
    a /= dist[:, None]
    cphi = a @ np.asarray(ks["direction"])
    base = ks["power"] / (4 * np.pi) * np.maximum(0, np.einsum("ij,ij->i", -a, N)) / dist**2 / np.pi
    half = ks["spot_size"] / 2
    ch = math.cos(half)
    zone = (cphi > ch) & (cphi < ch + (1 - ch) * ks["spot_blend"])
    ang = np.arccos(np.clip(cphi, -1, 1))
    col = np.asarray(ks["color"])[None, :]
    for label, att in (("cos-space smoothstep (model)", spot_atten(ks, a)),
                       ("angle-space smoothstep", smoothstep((half - ang) / (half * ks["spot_blend"]))),
                       ("linear in cos", np.clip((cphi - ch) / ((1 - ch) * ks["spot_blend"]), 0, 1))):
        compare("spot r=0 " + label, r["lighting"], (base * att)[:, None] * col)
        compare("  blend zone only", r["lighting"][zone], (base * att)[zone][:, None] * col, floor_frac=0.0)

    print("== area facing away from the plane (tilted): one-sided vs two-sided")
    ka = dict(_by_name("area_square"))
    d = -np.asarray(ka["direction"])
    kb = dict(ka, direction=d.tolist(), axes=frame_from_direction(d).T.tolist())
    r = run_case(kb, samples, seed, combined=False)
    P, N = r["positions"], r["normals"]
    ax = np.asarray(kb["axes"])
    L = kb["power"] / (np.pi * kb["size_x"] ** 2)
    one = L * area_irradiance(P, N, np.asarray(kb["position"]), ax[0], ax[1], kb["size_x"], kb["size_x"], False,
                              one_sided_normal=np.asarray(kb["direction"]))
    two = L * area_irradiance(P, N, np.asarray(kb["position"]), ax[0], ax[1], kb["size_x"], kb["size_x"], False, None)
    print(f"  max lighting {r['lighting'].max():.4e}; one-sided model max {one.max() / np.pi:.4e}, two-sided {two.max() / np.pi:.4e}")
    compare("area away: one-sided model", r["lighting"], (one / np.pi)[:, None] * np.asarray(kb["color"]))
    compare("area away: two-sided model", r["lighting"], (two / np.pi)[:, None] * np.asarray(kb["color"]))
    print("== area square: L = P/(pi A) vs P/A, P/(4A)")
    ka = dict(_by_name("area_square"))
    r = run_case(ka, samples, seed, combined=False)
    m = model_rgb(ka, r["positions"], r["normals"])
    for label, f in (("P/(pi A) (model)", 1.0), ("P/A", np.pi), ("P/(4A)", np.pi / 4)):
        compare("area " + label, r["lighting"], m * f)


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--samples", type=int, default=4096)
    ap.add_argument("--seed", type=int, default=3)
    ap.add_argument("--only", nargs="*")
    ap.add_argument("--no-write", action="store_true")
    ap.add_argument("--experiments", action="store_true", help="run the discriminating checks instead")
    args = ap.parse_args(argv)
    if args.experiments:
        experiments(args.samples)
        experiments_alternatives(args.samples)
        return
    for k in cases():
        if args.only and k["name"] not in args.only:
            continue
        res = run_case(k, args.samples, args.seed)
        model = model_rgb(k, res["positions"], res["normals"])
        print(f"[{k['name']}] bake {res['bake_seconds']:.1f}s", flush=True)
        compare(k["name"] + " lighting", res["lighting"], model)
        compare(k["name"] + " combined", res["combined"], ALBEDO * model)
        if not args.no_write:
            write_reference(k, res, args.samples, args.seed)


if __name__ == "__main__":
    main(sys.argv[1:])
