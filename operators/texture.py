"""Texture (lightmap) bakes: which texels each image has, their values, and writing the images.

    plan = texture.plan(context, props, targets)      # main thread, after the export
    bake(scene, plan.first_points, ...)                # the solver gathers the first nodes
    plan.evaluate(result, on_event, cancel)            # worker thread: refine, sample, margin (numpy only)
    texture.write(context, props, plan)                # main thread: images, files, preview

The solver is gathered at the adaptive nodes of solver.lightmap, not at every texel; each
texel averages ``samples`` x ``samples`` points of its box (Cycles' footprint) read from the
interpolant. Texels no triangle covers are empty; the first ring around the islands is
evaluated on the surface (the nearest point of a neighbouring texel's triangle), the rest of
the margin is dilated.
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass, field

import numpy as np

from . import texels

SAMPLES = 3  # per axis: 9 samples a texel (texels.box_filter)
CHUNK = 1 << 16  # texels per lookup batch (bounds memory)
UV_NAME = "RadiosityUV"
ATLAS_SUFFIX = "atlas"


@dataclass
class MeshTexels:
    """One baked mesh's lightmap geometry, world space (from the export)."""

    uv_tris: np.ndarray  # (T, 3, 2) UVs of the fan triangles' corners
    corners: np.ndarray  # (T, 3, 3) metres
    normals: np.ndarray  # (T, 3, 3) shading normals at the corners (flat: the face normal)
    triangles: np.ndarray  # (T,) index into Scene.triangles
    tri_verts: np.ndarray  # (T, 3) mesh vertex of each corner (continuity of the UV layout)
    uv_name: str = ""


def mesh_texels(uv, world, tri_c, tri_v, cross, tri_area, smooth_tri, corner_normals, first_triangle, uv_name=""):
    """MeshTexels of one mesh: uv (L, 2) per corner, world (V, 3), fan triangles tri_c / tri_v (T, 3),
    cross (T, 3) and tri_area (T,) of the world triangles, smooth_tri (T,) bool, corner_normals
    (L, 3) or None, first_triangle: this mesh's first index in Scene.triangles."""
    n = cross / np.maximum(2.0 * tri_area, 1e-300)[:, None]
    normals = np.repeat(n[:, None, :], 3, axis=1)
    if corner_normals is not None and smooth_tri.any():
        normals[smooth_tri] = corner_normals[tri_c[smooth_tri]]
    return MeshTexels(uv[tri_c], world[tri_v], normals, first_triangle + np.arange(len(tri_c)), tri_v, uv_name)


@dataclass
class ImagePlan:
    name: str
    objects: list
    size: tuple  # (width, height)
    start: int  # this image's triangles in the plan's surface
    stop: int
    tri: np.ndarray  # (N,) covered texels: triangle (local to the image)
    bary: np.ndarray  # (N, 3) at the texel centre
    pixel: np.ndarray  # (N,) y * width + x
    ring_tri: np.ndarray
    ring_bary: np.ndarray
    ring_pixel: np.ndarray
    grad: np.ndarray  # (T, 2, 3) barycentric gradients per texel
    neighbours: np.ndarray  # (T, 3)
    uv_tris: np.ndarray
    uv_names: dict  # {object name: UV map baked through}
    rgba: np.ndarray | None = None  # (H, W, 4) float32 after evaluate()


@dataclass
class TexturePlan:
    images: list
    surface: object  # solver.lightmap.Surface over every image's triangles
    first_points: object  # solver.BakePoints: the first nodes (the bake's own bake points)
    quantity: str
    margin: int
    samples: int = SAMPLES
    coarse: float = 8.0
    tolerance: float = 0.05
    stats: dict = field(default_factory=dict)

    def evaluate(self, result, on_event=None, cancel=None):
        """Refine the interpolant on the solved scene and fill every image's texels (no bpy)."""
        import time

        from ..solver import lightmap
        from ..solver.events import Reporter
        from ..solver.visibility import RayCaster

        rep = Reporter(on_event, cancel)
        rep.status("texture", f"lightmap nodes on {len(self.surface)} triangles", 0.95)
        t0 = time.perf_counter()
        sol = result.solution
        caster = RayCaster(sol.world_vertices, sol.tris_all[sol.to_kept >= 0], sol.settings.threads)
        try:
            interp = lightmap.build(self.surface, lambda p: result.evaluate(p, on_event, cancel)[1],
                                    sol.scene, caster, coarse=self.coarse, tolerance=self.tolerance,
                                    seed_points=self.first_points, seed_values=result.lighting,
                                    check=rep.check, cut_lines=lightmap.CutLines(self.surface, *sol.cut_lines()))
        finally:
            caster.close()
        t1 = time.perf_counter()
        rho = np.clip(np.nan_to_num(np.asarray(sol.scene.reflectance, float).reshape(-1, 3)), 0.0, 0.999)
        emit = np.maximum(np.nan_to_num(np.asarray(sol.scene.emission, float).reshape(-1, 3), posinf=0.0), 0.0)
        texel_count = edge_texels = 0
        for im in self.images:
            w, h = im.size
            rgb = np.zeros((w * h, 3))
            filled = np.zeros(w * h, dtype=bool)

            def values(tri, bary, start=im.start):
                return self._values(interp, start + tri, bary, rho, emit)

            rgb[im.pixel], edge = texels.box_filter(values, im.tri, im.bary, im.pixel, im.size, im.grad, im.uv_tris,
                                                    im.neighbours, self.samples, CHUNK, rep.check)
            filled[im.pixel] = True
            edge_texels += edge
            if self.margin > 0 and len(im.ring_pixel):
                rgb[im.ring_pixel] = self._values(interp, im.start + im.ring_tri, im.ring_bary, rho, emit)
                filled[im.ring_pixel] = True
            rgb, filled = texels.fill_margin(rgb.reshape(h, w, 3), filled.reshape(h, w), self.margin - 1)
            rgba = np.zeros((h, w, 4), dtype=np.float32)
            rgba[..., :3] = rgb
            rgba[..., 3] = filled
            im.rgba = rgba
            texel_count += len(im.pixel)
        self.stats = dict(interp.stats, texels=int(texel_count), samples_per_texel=self.samples ** 2,
                          edge_texels=edge_texels, samples_per_edge_texel=max(texels.EDGE_SAMPLES, self.samples) ** 2,
                          refine_seconds=round(t1 - t0, 3), sample_seconds=round(time.perf_counter() - t1, 3))

    def _values(self, interp, tri, bary, rho, emit):
        lit = interp.lookup(tri, bary)
        if self.quantity != "COMBINED":
            return lit
        st = self.surface.triangles[tri]
        return emit[st] + rho[st] * lit


def image_size(props, objs_area, uv_area, override=None):
    """(width, height): the object's override, the fixed size, or from the texel density."""
    if override:
        s = int(override)
    elif props.texture_size_mode == "DENSITY":
        s = props.texel_density * math.sqrt(max(objs_area, 1e-12) / max(uv_area, 1e-6))
        s = int(math.ceil(s / 8.0) * 8)
    else:
        s = int(props.texture_size)
    s = min(max(s, 8), 8192)
    return s, s


def _uv_area(uv_tris):
    e1, e2 = uv_tris[:, 1] - uv_tris[:, 0], uv_tris[:, 2] - uv_tris[:, 0]
    return float(0.5 * np.abs(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]).sum())


def _world_area(corners):
    return float(0.5 * np.linalg.norm(np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0]),
                                      axis=1).sum())


SIZE_KEY = "radiosity_texture_size"  # per-object override of the image size (custom property)


def image_names(props, object_names):
    """{object name: image name}: one image per object, or one atlas for all."""
    from .writers import image_name

    attr = props.attribute_name.strip()
    if props.use_texture_atlas:
        return {n: f"{attr}_{ATLAS_SUFFIX}" for n in object_names}
    return {n: image_name(n, attr) for n in object_names}


def plan(context, props, targets) -> TexturePlan:
    """Group the targets' MeshTexels into images, rasterize them, pick the first nodes."""
    import bpy

    from ..solver import lightmap

    names = image_names(props, [t.object_name for t in targets])
    groups = {}
    for t in targets:
        groups.setdefault(names[t.object_name], []).append(t)
    images, parts = [], []
    start = 0
    for name, ts in groups.items():
        mt = [t.texels for t in ts]
        uv_tris = np.concatenate([m.uv_tris for m in mt])
        corners = np.concatenate([m.corners for m in mt])
        verts, off = [], 0
        for m in mt:  # vertex ids per object, so two objects never look continuous
            verts.append(m.tri_verts + off)
            off += int(m.tri_verts.max(initial=-1)) + 1
        tri_verts = np.concatenate(verts)
        override = None
        if len(ts) == 1:
            ob = bpy.data.objects.get(ts[0].object_name)
            override = ob.get(SIZE_KEY) if ob is not None else None
        w, h = image_size(props, _world_area(corners), _uv_area(uv_tris), override)
        tri, bary, pix = texels.rasterize(uv_tris, w, h)
        rt, rb, rp = texels.ring(uv_tris, tri, pix, w, h)
        images.append(ImagePlan(name, [t.object_name for t in ts], (w, h), start, start + len(uv_tris), tri, bary,
                                pix, rt, rb, rp, texels.bary_gradients(uv_tris, w, h),
                                texels.uv_neighbours(uv_tris, tri_verts), uv_tris,
                                {t.object_name: t.texels.uv_name for t in ts}))
        for t in ts:  # what the rest of the add-on (rollback) knows of a texture target
            t.pixels, t.size = pix, (w, h)
        parts.append((mt, max(w, h)))
        start += len(uv_tris)
    uv_all = np.concatenate([m.uv_tris for mt, _ in parts for m in mt])
    size_all = np.concatenate([np.full(sum(len(m.triangles) for m in mt), s) for mt, s in parts])
    longest = lightmap.triangle_texels(uv_all) * size_all
    surface = lightmap.Surface(np.concatenate([m.corners for mt, _ in parts for m in mt]),
                               np.concatenate([m.normals for mt, _ in parts for m in mt]),
                               np.concatenate([m.triangles for mt, _ in parts for m in mt]), longest)
    coarse = float(props.texture_node_spacing)
    return TexturePlan(images, surface, lightmap.first_points(surface, coarse), props.quantity,
                       int(props.texture_margin), int(props.texture_samples), coarse,
                       float(props.texture_tolerance))


# -- the main-thread side: UV maps, images, files, preview ------------------------------------------

def needs_uv(obj, uv_map: str) -> bool:
    layers = obj.data.uv_layers
    return not layers or bool(uv_map and layers.get(uv_map) is None)


def unwrap(context, obj, method: str, margin: float = 0.02) -> np.ndarray:
    """(L, 2) UVs from Blender's own unwrapping of a temporary copy of ``obj`` (the object is not touched).

    method: 'LIGHTMAP' (Lightmap Pack) or 'SMART' (Smart UV Project)."""
    import bpy

    view_layer = context.view_layer
    active, selected = view_layer.objects.active, [o for o in view_layer.objects if o.select_get()]
    mesh = obj.data.copy()
    tmp = bpy.data.objects.new("radiosity_unwrap", mesh)
    tmp.matrix_world = obj.matrix_world
    context.scene.collection.objects.link(tmp)
    try:
        for o in selected:
            o.select_set(False)
        view_layer.objects.active = tmp
        tmp.select_set(True)
        layer = mesh.uv_layers.new(name=UV_NAME)
        mesh.uv_layers.active = layer
        bpy.ops.object.mode_set(mode="EDIT")
        bpy.ops.mesh.select_all(action="SELECT")
        if method == "LIGHTMAP":
            bpy.ops.uv.lightmap_pack(PREF_CONTEXT="ALL_FACES", PREF_PACK_IN_ONE=True, PREF_MARGIN_DIV=0.2)
        else:
            bpy.ops.uv.smart_project(island_margin=margin)
        bpy.ops.object.mode_set(mode="OBJECT")
        uv = np.empty(len(mesh.loops) * 2, dtype=np.float32)
        mesh.uv_layers[UV_NAME].data.foreach_get("uv", uv)
        return uv.reshape(-1, 2).astype(np.float64)
    finally:
        if context.mode != "OBJECT":
            bpy.ops.object.mode_set(mode="OBJECT")
        bpy.data.objects.remove(tmp)
        bpy.data.meshes.remove(mesh)
        for o in selected:
            o.select_set(True)
        view_layer.objects.active = active


def add_uv_layer(obj, uv: np.ndarray):
    """Write ``uv`` as the mesh's RadiosityUV layer (made or replaced; other UV maps untouched)."""
    layers = obj.data.uv_layers
    active = layers.active.name if layers.active is not None else None
    layer = layers.get(UV_NAME) or layers.new(name=UV_NAME, do_init=False)
    layer.data.foreach_set("uv", uv.astype(np.float32).ravel())
    if active is not None and layers.get(active) is not None:
        layers.active = layers[active]


def write(context, props, plan_: TexturePlan, uv_created=None) -> list:
    """Write every image of the plan; returns the files written. uv_created: {object: (L, 2)}."""
    import bpy

    from . import writers

    for name, uv in (uv_created or {}).items():
        ob = bpy.data.objects.get(name)
        if ob is not None and len(ob.data.loops) == len(uv):
            add_uv_layer(ob, uv)
    files = []
    for im in plan_.images:
        img = writers.write_image(im.name, im.size, im.rgba, im.uv_names)
        if props.texture_output != "PACK":
            files.append(writers.save_image(context.scene, img, bpy.path.abspath(props.texture_folder),
                                            props.texture_output, props.overwrite))
    if props.use_preview_material:
        set_preview(context, [(im.name, im.objects, im.uv_names) for im in plan_.images], True)
    return files


# -- preview: per-object material variants showing the lightmap as emission -------------------------

PREVIEW_KEY = "radiosity_bake_preview"  # on preview materials; on objects: the slots we switched


def preview_material(image, uv_name: str):
    import bpy

    name = f"{image.name} Preview"
    mat = bpy.data.materials.get(name)
    if mat is None or not mat.get(PREVIEW_KEY):
        mat = bpy.data.materials.new(name)
        mat[PREVIEW_KEY] = True
    import warnings
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        mat.use_nodes = True
    nt = mat.node_tree
    nt.nodes.clear()
    uvn = nt.nodes.new("ShaderNodeUVMap")
    uvn.uv_map = uv_name
    uvn.location = (-700, 0)
    tex = nt.nodes.new("ShaderNodeTexImage")
    tex.image = image
    tex.interpolation = "Linear"
    tex.location = (-450, 0)
    emit = nt.nodes.new("ShaderNodeEmission")
    emit.inputs["Strength"].default_value = 1.0
    out = nt.nodes.new("ShaderNodeOutputMaterial")
    out.location = (250, 0)
    nt.links.new(uvn.outputs["UV"], tex.inputs["Vector"])
    nt.links.new(tex.outputs["Color"], emit.inputs["Color"])
    nt.links.new(emit.outputs["Emission"], out.inputs["Surface"])
    return mat


def set_preview(context, images, on: bool):
    """Each baked object's material slots link to the object (not the mesh) and show the preview;
    off puts the slots back to the mesh's materials, which were never changed.

    images: [(image name, object names, {object name: UV map})]."""
    import bpy

    if not on:
        for ob in bpy.data.objects:
            if ob.get(PREVIEW_KEY):
                for slot in ob.material_slots:
                    slot.link = "DATA"
                del ob[PREVIEW_KEY]
        return
    for image_name_, objects, uv_names in images:
        img = bpy.data.images.get(image_name_)
        for name in objects:
            ob = bpy.data.objects.get(name)
            if ob is None or img is None:
                continue
            mat = preview_material(img, uv_names.get(name, ""))
            if not ob.material_slots:
                ob.data.materials.append(None)
            for slot in ob.material_slots:
                slot.link = "OBJECT"
                slot.material = mat
            ob[PREVIEW_KEY] = True


def baked_images(context, props):
    """The images a previous texture bake made for the scene's meshes, as set_preview wants them."""
    import bpy

    from . import writers

    meshes = [o.name for o in context.view_layer.objects if o.type == "MESH"]
    out = {}
    for obj_name, img_name in image_names(props, meshes).items():
        img = bpy.data.images.get(img_name)
        if img is not None and img.get(writers.IMAGE_OWNER_KEY):
            try:
                uv = json.loads(img.get(writers.IMAGE_UV_KEY, "{}"))
            except (TypeError, ValueError):
                uv = {}
            out.setdefault(img_name, ([], {}))
            out[img_name][0].append(obj_name)
            out[img_name][1][obj_name] = str(uv.get(obj_name, ""))
    return [(k, objs, uvs) for k, (objs, uvs) in out.items()]
