"""Refined-mesh output: a new object ``<name>_radiosity`` per baked mesh, whose faces are the solved
elements (solver/refined.py), in the collection ``Radiosity Bake``.

The original object is left as it is (optionally hidden in renders). Objects this add-on made carry
the custom property ``SOURCE_KEY`` (the original's name); a re-bake replaces those and nothing
else, and they never take part in a bake themselves (``transport_view``), nor do originals
count as hidden because we hid them.
"""
from __future__ import annotations

from contextlib import contextmanager

import numpy as np

COLLECTION = "Radiosity Bake"
SUFFIX = "_radiosity"
SOURCE_KEY = "radiosity_bake_source"  # on objects we made: the original object's name
HIDDEN_KEY = "radiosity_bake_hid_render"  # on originals we hid from render
INSPECTION = ("Radiosity Importance", "Radiosity Level", "Radiosity Error")


def is_output(obj) -> bool:
    return obj.get(SOURCE_KEY) is not None


@contextmanager
def transport_view(scene):
    """The scene as the bake should see it: our refined objects out, originals we hid back in."""
    changed = []
    for obj in scene.objects:
        want = None
        if is_output(obj):
            want = True
        elif obj.get(HIDDEN_KEY):
            want = False
        if want is not None and obj.hide_render != want:
            changed.append((obj, obj.hide_render))
            obj.hide_render = want
    try:
        yield
    finally:
        for obj, was in changed:
            obj.hide_render = was


def check(props):
    """One-line reason the settings cannot make refined meshes, or None."""
    if props.output_mesh == "REFINED" and props.target != "VERTEX_COLORS":
        return "Refined mesh output writes colour attributes: set Target to Color Attribute"
    return None


def plan(job):
    """Main thread, before solving: each target's Scene.triangles indices (its fan triangles are
    contiguous) and, where it has smooth faces, its triangles' corner normals (world space)."""
    import bpy

    from .export import corner_normals

    job.refined_triangles, job.refined_normals = [], []
    for t in job.targets:
        obj = bpy.data.objects[t.object_name]
        me = obj.data
        m = np.array(obj.matrix_world, dtype=np.float64)
        tri_c, tri_face = _fan(me, np.linalg.det(m[:3, :3]) < 0)
        # corner 0 of polygon 0 lies on the object's first triangle (export.corner_triangle)
        first = int(job.points.triangles[t.start])
        ids = np.arange(first, first + len(tri_c))
        job.refined_triangles.append(ids)
        smooth = np.zeros(len(me.polygons), dtype=bool)
        me.polygons.foreach_get("use_smooth", smooth)
        if not smooth.any():
            job.refined_normals.append(None)
            continue
        p = np.asarray(job.scene.vertices)[np.asarray(job.scene.triangles)[ids]]
        flat = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
        flat /= np.maximum(np.linalg.norm(flat, axis=1, keepdims=True), 1e-300)
        n = np.repeat(flat[:, None], 3, axis=1)
        sm = smooth[tri_face]
        n[sm] = corner_normals(me, m[:3, :3])[tri_c[sm]]
        job.refined_normals.append(n)


def solve(job, result, on_event, cancel):
    """Worker thread, no bpy: the refined meshes of job's targets from the solved result."""
    from ..solver import refined

    meshes, info = refined.bake_meshes(result, job.refined_triangles, max_faces=job.info["face_budget"],
                                       error_threshold=job.settings.error_threshold,
                                       quantity=job.info["quantity"], corner_normals=job.refined_normals,
                                       inspect=job.info.get("inspect", False),
                                       on_event=on_event, cancel=cancel)
    return meshes, info


def _remove_outputs(source_name):
    import bpy

    for obj in [o for o in bpy.data.objects if o.get(SOURCE_KEY) == source_name]:
        me = obj.data
        bpy.data.objects.remove(obj)
        if me is not None and me.users == 0:
            bpy.data.meshes.remove(me)


def _collection(scene):
    import bpy

    coll = bpy.data.collections.get(COLLECTION)
    if coll is None:
        coll = bpy.data.collections.new(COLLECTION)
    if coll.name not in {c.name for c in scene.collection.children_recursive}:
        scene.collection.children.link(coll)
    return coll


def _fan(me, flip):
    from .export import fan

    n = len(me.polygons)
    loop_start = np.empty(n, dtype=np.int64)
    loop_total = np.empty(n, dtype=np.int64)
    me.polygons.foreach_get("loop_start", loop_start)
    me.polygons.foreach_get("loop_total", loop_total)
    return fan(loop_start, loop_total, flip)


def replace_previous(job):
    """Last step of a successful write: remove the refined objects of earlier bakes, and tag and
    name the new ones (until then a failed write can roll back to the earlier ones)."""
    for obj, orig in job.refined_made:
        _remove_outputs(orig.name)
    for obj, orig in job.refined_made:
        obj[SOURCE_KEY] = orig.name
        want = orig.name + SUFFIX
        if obj.name != want:
            obj.name = want
            obj.data.name = want


def write(context, props, job, summary):
    """Main thread: new refined objects for the baked originals (replace_previous() finishes)."""
    import bpy

    from . import writers

    meshes, info = job.refined
    coll = _collection(context.scene)
    quantity = job.info["quantity"]
    name = job.info["attribute"]
    made = []
    for target, rm in zip(job.targets, meshes):
        orig = bpy.data.objects.get(target.object_name)
        if orig is None or orig.type != "MESH" or len(orig.data.loops) != target.stop - target.start:
            summary["warnings"].append(f"object '{target.object_name}' changed during the bake; no refined mesh made")
            continue
        m = np.array(orig.matrix_world, dtype=np.float64)
        flip = np.linalg.det(m[:3, :3]) < 0
        src = orig.data
        tri_c, tri_face = _fan(src, flip)
        local_tri = rm.face_root - rm.triangles[0]  # index among the object's fan triangles
        faces = rm.faces
        bary = rm.corner_bary
        colours = rm.combined if quantity == "COMBINED" else rm.lighting
        if flip:  # a mirrored object: our faces are wound for the world, Blender winds them locally
            faces, bary, colours = faces[:, ::-1], bary[:, ::-1], colours[:, ::-1]
        local = (rm.positions - m[:3, 3]) @ np.linalg.pinv(m[:3, :3]).T  # pinv: a scale of 0 is legal
        me = bpy.data.meshes.new(orig.name + SUFFIX)
        me.from_pydata(local.tolist(), [], faces.tolist())
        for slot in orig.material_slots:
            me.materials.append(slot.material)
        poly = tri_face[local_tri]
        n_src = len(src.polygons)
        mat = np.zeros(n_src, dtype=np.int32)
        smooth = np.zeros(n_src, dtype=bool)
        if n_src:
            src.polygons.foreach_get("material_index", mat)
            src.polygons.foreach_get("use_smooth", smooth)
        me.polygons.foreach_set("material_index", mat[poly])
        me.polygons.foreach_set("use_smooth", smooth[poly])
        for layer in src.uv_layers:
            uv = np.empty(len(src.loops) * 2, dtype=np.float32)
            layer.data.foreach_get("uv", uv)
            corner_uv = np.einsum("fkj,fjc->fkc", bary, uv.reshape(-1, 2)[tri_c[local_tri]].astype(np.float64))
            new = me.uv_layers.new(name=layer.name)
            new.data.foreach_set("uv", corner_uv.astype(np.float32).ravel())
            if layer.active_render:
                new.active_render = True
            if layer.active:
                me.uv_layers.active = new
        vals = writers.to_domain(colours.reshape(-1, 3), faces.ravel(), len(local), job.info["domain"])
        writers.write_color_attribute(me, name, job.info["domain"], vals)
        if props.use_inspection:
            for attr, data in zip(INSPECTION, (rm.importance, rm.level, rm.error)):
                a = me.attributes.new(attr, "INT" if attr == "Radiosity Level" else "FLOAT", "FACE")
                a.data.foreach_set("value", np.asarray(data, dtype=np.int32 if attr == "Radiosity Level"
                                                        else np.float32))
        me.update()
        obj = bpy.data.objects.new(orig.name + SUFFIX, me)
        made.append((obj, orig))
        coll.objects.link(obj)
        obj.parent = orig.parent
        if orig.parent is not None:
            obj.parent_type = orig.parent_type
            obj.parent_bone = orig.parent_bone
            obj.matrix_parent_inverse = orig.matrix_parent_inverse.copy()
        obj.matrix_world = orig.matrix_world.copy()
        if props.hide_original:
            orig.hide_render = True
            orig[HIDDEN_KEY] = True
        elif orig.get(HIDDEN_KEY):
            orig.hide_render = False
            del orig[HIDDEN_KEY]
    names = []
    for obj, orig in made:
        want = orig.name + SUFFIX
        other = bpy.data.objects.get(want)
        if other is not None and other != obj and not is_output(other):
            summary["warnings"].append(f"an object '{want}' exists that Radiosity Bake did not make; "
                                       f"the refined mesh is '{obj.name}'")
            names.append(obj.name)
        else:
            names.append(want)  # the name it gets once the previous output is gone
    context.view_layer.update()
    job.refined_made = made
    summary["refined"] = {**info, "objects": names}
    if info["budget_reached"]:
        summary["warnings"].append(f"face budget of {info['max_faces']:,} reached: the refined meshes are coarser "
                                   f"than the error target asks")
    return made
