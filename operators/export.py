"""Evaluated depsgraph -> solver scene arrays and bake points.

Geometry is taken from ``depsgraph.object_instances`` (modifiers applied; collection,
particle and geometry-nodes instances included) in world space. Objects with a
negative-determinant matrix get their triangle winding reversed so the face normal
stays the one Cycles uses. Bake points follow Cycles' colour-attribute bake: one
per face corner, at the corner's vertex, with the normal Cycles shades that corner with
(flat: the geometric normal of the corner's triangle; smooth: the corner's split normal).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from . import materials
from . import texture as texmod

GEOMETRY_TYPES = {"MESH", "CURVE", "CURVES", "SURFACE", "META", "FONT"}


@dataclass
class BakeTarget:
    """One mesh object the bake writes to, and where its corners sit among the bake points."""

    object_name: str
    mesh_name: str
    start: int  # first bake point (= first face corner)
    stop: int
    corner_vertex: np.ndarray  # (L,) int: vertex of each corner, to average the POINT domain
    num_vertices: int
    pixels: np.ndarray | None = None  # texture bakes: (N,) the covered texels of its image (texture.plan)
    size: tuple | None = None  # texture bakes: (width, height)
    texels: object = None  # texture bakes: texture.MeshTexels


@dataclass
class Exported:
    vertices: np.ndarray
    triangles: np.ndarray
    triangle_face: np.ndarray
    reflectance: np.ndarray
    emission: np.ndarray
    positions: np.ndarray  # bake points
    normals: np.ndarray
    point_triangles: np.ndarray
    targets: list = field(default_factory=list)
    warnings: list = field(default_factory=list)
    objects: int = 0  # objects taking part in transport


class _Warn:
    def __init__(self):
        self.seen = []

    def __call__(self, msg):
        if msg not in self.seen:
            self.seen.append(msg)


def render_visible_collections(scene, view_layer):
    """Collections whose objects render: not hidden from render, not excluded in the view layer."""
    visible = set()

    def walk(layer_coll):
        coll = layer_coll.collection
        if layer_coll.exclude or coll.hide_render:
            return
        visible.add(coll.name_full)
        for child in layer_coll.children:
            walk(child)

    walk(view_layer.layer_collection)
    return visible


def is_render_visible(obj, visible_collections) -> bool:
    obj = obj.original
    if obj.hide_render:
        return False
    return any(c.name_full in visible_collections for c in obj.users_collection) or \
        not obj.users_collection


def unwritable(obj) -> str | None:
    """One-line error when the bake could not write to ``obj``'s mesh (linked from a library)."""
    lib = obj.library or obj.data.library
    if lib is None:
        return None
    return (f"object '{obj.name}' uses mesh '{obj.data.name}' linked from library '{lib.filepath}', which "
            f"cannot be written; make it local or leave it out of the bake")


def mesh_arrays(mesh):
    """World-independent arrays of an (evaluated) mesh via foreach_get."""
    nv, nl, npoly = len(mesh.vertices), len(mesh.loops), len(mesh.polygons)
    co = np.empty(nv * 3, dtype=np.float32)
    mesh.vertices.foreach_get("co", co)
    loop_start = np.empty(npoly, dtype=np.int32)
    loop_total = np.empty(npoly, dtype=np.int32)
    mat_index = np.zeros(npoly, dtype=np.int32)
    mesh.polygons.foreach_get("loop_start", loop_start)
    mesh.polygons.foreach_get("loop_total", loop_total)
    if npoly:
        mesh.polygons.foreach_get("material_index", mat_index)
    corner_vert = np.empty(nl, dtype=np.int32)
    mesh.loops.foreach_get("vertex_index", corner_vert)
    return co.reshape(-1, 3).astype(np.float64), loop_start.astype(np.int64), loop_total.astype(np.int64), \
        mat_index.astype(np.int64), corner_vert.astype(np.int64)


def fan(loop_start, loop_total, flip):
    """Fan triangles over corners: (T, 3) corner indices, (T,) polygon index.

    Triangle k of a polygon is corners (0, k+1, k+2); flip swaps the last two (mirror).
    """
    ntri = np.maximum(loop_total - 2, 0)
    face = np.repeat(np.arange(len(loop_total)), ntri)
    k = np.arange(ntri.sum()) - np.repeat(np.cumsum(ntri) - ntri, ntri)
    base = loop_start[face]
    a, b, c = base, base + k + 1, base + k + 2
    if flip:
        b, c = c, b
    return np.stack([a, b, c], axis=1), face


def corner_triangle(loop_start, loop_total, tri_first):
    """Index (into this mesh's fan triangles) of the triangle Cycles bakes each corner on.

    Blender's colour-attribute bake walks the triangles in order and the first one holding a
    corner wins: corners 0, 1, 2 of a polygon lie on its triangle 0, corner j >= 3 on j - 2.
    (Quads triangulate as (0, 1, 2), (0, 2, 3) in Blender too; larger n-gons may differ.)
    """
    poly = np.repeat(np.arange(len(loop_total)), loop_total)
    j = np.arange(loop_total.sum()) - np.repeat(loop_start, loop_total)
    return tri_first[poly] + np.maximum(j - 2, 0)


def corner_normals(mesh, matrix3):
    """(L, 3) world-space smooth normals of the corners (custom split normals included)."""
    n = np.empty(len(mesh.loops) * 3, dtype=np.float32)
    mesh.corner_normals.foreach_get("vector", n)
    w = n.reshape(-1, 3).astype(np.float64) @ np.linalg.inv(matrix3)  # inverse-transpose, row vectors
    return w / np.maximum(np.linalg.norm(w, axis=1, keepdims=True), 1e-300)


def _uv_layer(mesh, uv_map):
    """The named UV map, else the render UV map, else the active one (or None)."""
    layer = mesh.uv_layers.get(uv_map) if uv_map else None
    if layer is None:
        layer = next((l for l in mesh.uv_layers if l.active_render), None) or mesh.uv_layers.active
    return layer


def _uv_name(mesh, uv_map):
    layer = _uv_layer(mesh, uv_map)
    return layer.name if layer is not None else ""


def _uv_corners(mesh, uv_map):
    layer = _uv_layer(mesh, uv_map)
    if layer is None:
        return None
    uv = np.empty(len(mesh.loops) * 2, dtype=np.float32)
    layer.data.foreach_get("uv", uv)
    return uv.reshape(-1, 2).astype(np.float64)


def face_surfaces(obj, mesh, mat_index, tri_corners, tri_face, tri_area, npoly, cache, warn):
    """(npoly, 3) albedo and emission for the faces of one evaluated mesh."""
    slots = [s.material for s in obj.material_slots] or [None]
    albedo = np.empty((npoly, 3))
    emission = np.empty((npoly, 3))
    mi = np.clip(mat_index, 0, len(slots) - 1)
    for k, mat in enumerate(slots):
        faces = np.nonzero(mi == k)[0]
        if not len(faces):
            continue
        key = mat.original.name_full if mat is not None else None
        if key not in cache:
            cache[key] = materials.surface_of(mat, warn)
        surf = cache[key]
        albedo[faces] = surf.albedo
        emission[faces] = surf.emission
        if surf.albedo_image is not None:
            uv = _uv_corners(mesh, surf.uv_map)
            if uv is None:
                warn(f"object '{obj.name}': material '{mat.name}' has an image but the mesh has no UV map")
                continue
            sel = np.isin(tri_face, faces)
            avg = materials.average_image(surf.albedo_image, uv[tri_corners[sel]], tri_area[sel],
                                          tri_face[sel], npoly)
            albedo[faces] = avg[faces] * surf.albedo_scale
    return albedo, emission


def corner_points(mesh, world, matrix3, loop_start, loop_total, corner_vert, tri_face, cross, tri_area):
    """Cycles' colour-attribute bake points: one per corner, at its vertex, on its triangle.

    The normal is the one Cycles shades the corner with: on flat faces the geometric normal of
    the corner's triangle (the polygon's area vector if that triangle is degenerate), on smooth
    faces the corner's split normal. Returns positions (L, 3), normals (L, 3), triangle (L,)
    (index into this mesh's fan triangles).
    """
    npoly = len(loop_start)
    ntri_poly = np.maximum(loop_total - 2, 0)
    tri_first = np.cumsum(ntri_poly) - ntri_poly
    corner_poly = np.repeat(np.arange(npoly), loop_total)
    corner_tri = corner_triangle(loop_start, loop_total, tri_first)
    fn = np.zeros((npoly, 3))
    np.add.at(fn, tri_face, cross)
    n = np.where(tri_area[:, None] > 0, cross, fn[tri_face])[corner_tri]
    ln = np.linalg.norm(n, axis=1, keepdims=True)
    n = np.where(ln > 0, n / np.maximum(ln, 1e-300), [0.0, 0.0, 1.0])
    smooth = np.zeros(npoly, dtype=bool)
    mesh.polygons.foreach_get("use_smooth", smooth)
    if smooth.any():
        sc = smooth[corner_poly]
        n[sc] = corner_normals(mesh, matrix3)[sc]
    return world[corner_vert], n, corner_tri


def mesh_texels(mesh, uv, world, tri_c, tri_v, cross, tri_area, tri_face, matrix3, first_triangle, uv_name):
    """The mesh's lightmap geometry (texture.MeshTexels): UV and world triangles, shading normals."""
    smooth = np.zeros(len(mesh.polygons), dtype=bool)
    mesh.polygons.foreach_get("use_smooth", smooth)
    cn = corner_normals(mesh, matrix3) if smooth.any() else None
    return texmod.mesh_texels(uv, world, tri_c, tri_v, cross, tri_area, smooth[tri_face], cn, first_triangle,
                               uv_name)


def export_geometry(depsgraph, scene, view_layer, bake_objects, texture=None, progress=None) -> Exported:
    """All render-visible geometry of the evaluated depsgraph; bake points for ``bake_objects``.

    bake_objects: original mesh objects to bake (their corners become bake points).
    texture: None for colour attributes, else {"uv_map": name or None, "uvs": {object name: (L, 2)}}:
    no bake points for those objects but their lightmap geometry (BakeTarget.texels), through
    the given UVs (e.g. a fresh RadiosityUV unwrap) or the UV map.
    progress: called with the share of the depsgraph's instances done (0 … 1), about a hundred
    times in all (a scene of thousands of objects takes seconds here).
    """
    warn = _Warn()
    visible = render_visible_collections(scene, view_layer)
    bake_names = {o.name_full for o in bake_objects}
    baked_meshes = {}
    mat_cache = {}
    verts, tris, tri_faces, refl, emit = [], [], [], [], []
    pos, nrm, ptri = [], [], []
    targets = []
    nvert = ntri = nface = npoint = 0
    nobjects = 0

    # Curves, text and surfaces show up twice: as themselves and as a mesh instance they
    # generate (parent = the curve). Keep the mesh instance, skip the object.
    as_instances = {inst.parent.original.name_full for inst in depsgraph.object_instances
                    if inst.is_instance and inst.parent is not None and inst.object.type == "MESH"
                    and inst.parent.type in GEOMETRY_TYPES and inst.parent.type != "MESH"}

    count = sum(1 for _ in depsgraph.object_instances) if progress is not None else 0
    every = max(1, count // 100)
    for k, inst in enumerate(depsgraph.object_instances):
        if progress is not None and k % every == 0:
            progress(k / max(count, 1))
        obj = inst.object
        if obj.type not in GEOMETRY_TYPES:
            continue
        if not inst.is_instance and obj.type != "MESH" and obj.original.name_full in as_instances:
            continue
        if inst.is_instance:
            parent = inst.parent
            if parent is not None and not is_render_visible(parent, visible):
                continue
            if obj.original.hide_render:
                continue
        elif not is_render_visible(obj, visible):
            continue
        to_clear = obj.type != "MESH"
        mesh = obj.to_mesh() if to_clear else obj.data
        if mesh is None:
            continue
        try:
            co, loop_start, loop_total, mat_index, corner_vert = mesh_arrays(mesh)
            if not len(loop_start):
                if not inst.is_instance and obj.original.name_full in bake_names:
                    warn(f"object '{obj.original.name}': its evaluated mesh has no faces (modifiers change "
                         f"its topology, e.g. into instances); not baked")
                continue
            m = np.array(inst.matrix_world, dtype=np.float64)
            world = co @ m[:3, :3].T + m[:3, 3]
            bad = ~np.isfinite(world).all(axis=1)
            if bad.any():  # the solver leaves their faces out; say which object they are on
                warn(f"object '{obj.original.name}': {int(bad.sum())} vertices with NaN/inf coordinates; "
                     f"the faces using them are left out")
            flip = np.linalg.det(m[:3, :3]) < 0
            tri_c, tri_face = fan(loop_start, loop_total, flip)
            tri_v = corner_vert[tri_c]
            p = world[tri_v]
            cross = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
            tri_area = 0.5 * np.linalg.norm(cross, axis=1)
            npoly = len(loop_start)
            albedo, emission = face_surfaces(obj, mesh, mat_index, tri_c, tri_face, tri_area, npoly,
                                             mat_cache, warn)
            nobjects += 1

            if not inst.is_instance and obj.original.name_full in bake_names:
                orig = obj.original
                key = orig.data.name_full
                if key in baked_meshes:
                    warn(f"object '{orig.name}' shares mesh '{orig.data.name}' with '{baked_meshes[key]}'; "
                         f"baked once")
                elif len(orig.data.loops) != len(mesh.loops) or len(orig.data.vertices) != len(mesh.vertices):
                    warn(f"object '{orig.name}': modifiers change its topology, so it cannot be baked "
                         f"(it still takes part in lighting); apply them first")
                else:
                    baked_meshes[key] = orig.name
                    if texture is None:
                        tp, tn, tt = corner_points(mesh, world, m[:3, :3], loop_start, loop_total, corner_vert,
                                                   tri_face, cross, tri_area)
                        tpix, size = None, None
                    else:
                        mt = None
                        uv = texture["uvs"].get(orig.name)
                        uv_name = texmod.UV_NAME
                        if uv is None:
                            uv = _uv_corners(mesh, texture["uv_map"])
                            uv_name = _uv_name(mesh, texture["uv_map"])
                        if uv is None:
                            warn(f"object '{orig.name}' has no UV map; not baked")
                        else:
                            mt = mesh_texels(mesh, uv, world, tri_c, tri_v, cross, tri_area, tri_face, m[:3, :3],
                                             ntri, uv_name)
                        tp = None
                        if mt is not None:
                            targets.append(BakeTarget(orig.name, orig.data.name, npoint, npoint,
                                                      corner_vert.copy(), len(mesh.vertices), texels=mt))
                    if tp is not None:
                        pos.append(tp)
                        nrm.append(tn)
                        ptri.append(ntri + tt)
                        targets.append(BakeTarget(orig.name, orig.data.name, npoint, npoint + len(tp),
                                                  corner_vert.copy(), len(mesh.vertices), tpix, size))
                        npoint += len(tp)

            verts.append(world)
            tris.append(nvert + tri_v)
            tri_faces.append(nface + tri_face)
            refl.append(albedo[tri_face])
            emit.append(emission[tri_face])
            nvert += len(world)
            ntri += len(tri_v)
            nface += npoly
        finally:
            if to_clear:
                obj.to_mesh_clear()

    if progress is not None:
        progress(1.0)

    def cat(parts, shape, dtype=np.float64):
        return np.concatenate(parts).astype(dtype) if parts else np.zeros(shape, dtype=dtype)

    return Exported(
        vertices=cat(verts, (0, 3)), triangles=cat(tris, (0, 3), np.int64),
        triangle_face=cat(tri_faces, (0,), np.int64), reflectance=cat(refl, (0, 3)),
        emission=cat(emit, (0, 3)), positions=cat(pos, (0, 3)), normals=cat(nrm, (0, 3)),
        point_triangles=cat(ptri, (0,), np.int64), targets=targets, warnings=warn.seen, objects=nobjects)
