"""Scene builders and probes for the Blender tests (bpy, numpy)."""
import hashlib
import json

import bpy
import numpy as np

# Quick solver settings: these tests check the plumbing, not the accuracy.
QUICK = dict(error_threshold=0.06, use_importance=False, max_elements=400)


def configure(**kw):
    s = bpy.context.scene.radiosity
    for k, v in {**QUICK, **kw}.items():
        setattr(s, k, v)
    return s


def cornell(grid=2):
    from tests.scenes.cornell_bpy import build_cornell

    return build_cornell(grid=grid)


def material(name, base=(0.8, 0.8, 0.8), emission=(0, 0, 0), strength=0.0, metallic=0.0, transmission=0.0):
    m = bpy.data.materials.new(name)
    m.use_nodes = True
    p = m.node_tree.nodes["Principled BSDF"]
    p.inputs["Base Color"].default_value = (*base, 1.0)
    p.inputs["Metallic"].default_value = metallic
    p.inputs["Transmission Weight"].default_value = transmission
    p.inputs["Emission Color"].default_value = (*emission, 1.0)
    p.inputs["Emission Strength"].default_value = strength
    return m


def grid_mesh(name, n=2, size=1.0, z=0.0, flip=False, mat=None, link=True, uv=False):
    """An n x n quad grid in the plane z, normal +Z (or -Z with flip); uv: UVs = (x, y) / size + 0.5."""
    t = np.linspace(-size / 2, size / 2, n + 1)
    X, Y = np.meshgrid(t, t, indexing="xy")
    verts = [(float(x), float(y), z) for x, y in zip(X.ravel(), Y.ravel())]
    faces = []
    for j in range(n):
        for i in range(n):
            a = j * (n + 1) + i
            f = (a, a + 1, a + n + 2, a + n + 1)
            faces.append(f[::-1] if flip else f)
    me = bpy.data.meshes.new(name)
    me.from_pydata(verts, [], faces)
    me.update()
    if mat is not None:
        me.materials.append(mat)
    if uv:
        layer = me.uv_layers.new(name="UVMap")
        corner_xy = np.array([verts[l.vertex_index][:2] for l in me.loops]) / size + 0.5
        layer.data.foreach_set("uv", corner_xy.astype(np.float32).ravel())
    ob = bpy.data.objects.new(name, me)
    if link:
        bpy.context.scene.collection.objects.link(ob)
    return ob


def lamp_over_floor(n=2, uv=False):
    """A floor with an emissive quad above it facing down: the smallest lit scene."""
    floor = grid_mesh("floor", n=n, size=2.0, mat=material("grey", (0.5, 0.5, 0.5)), uv=uv)
    lamp = grid_mesh("lamp", n=1, size=0.5, z=1.0, flip=True,
                     mat=material("glow", (0, 0, 0), (1, 1, 1), 5.0))
    bpy.context.view_layer.update()
    return floor, lamp


def colors(obj, name="Radiosity"):
    a = obj.data.color_attributes[name]
    v = np.empty(len(a.data) * 4, dtype=np.float32)
    a.data.foreach_get("color", v)
    return v.reshape(-1, 4)


def snapshot():
    """A digest of everything a bake could change: mesh attributes, custom properties, settings."""
    h = {}
    for me in bpy.data.meshes:
        items = []
        for a in me.attributes:
            if a.name.startswith("."):
                continue
            n = len(a.data)
            vals = b""
            for prop in ("color", "value", "vector"):
                if hasattr(a.data[0] if n else None, prop):
                    width = {"color": 4, "vector": 3}.get(prop, 1)
                    buf = np.empty(n * width, dtype=np.float32 if a.data_type not in ("INT", "BOOLEAN") else
                                   (np.int32 if a.data_type == "INT" else bool))
                    a.data.foreach_get(prop, buf)
                    vals = buf.tobytes()
                    break
            items.append((a.name, a.domain, a.data_type, hashlib.sha1(vals).hexdigest()))
        props = {k: str(me[k]) for k in me.keys()}
        ca = me.color_attributes
        h[me.name] = (sorted(items), props, ca.active_color_name, ca.render_color_index)
    s = bpy.context.scene.radiosity
    h["_settings"] = s.last_report
    h["_objects"] = sorted(o.name for o in bpy.data.objects)
    h["_images"] = sorted(i.name for i in bpy.data.images)
    return json.dumps(h, sort_keys=True)


def last_report():
    return json.loads(bpy.context.scene.radiosity.last_report)
