"""Export: evaluated depsgraph -> solver arrays, materials, lights, world, cameras."""
import math

import bpy
import numpy as np
import pytest
from mathutils import Matrix

from bl_helpers import grid_mesh, material


def export_all(mod, bake=None):
    export = mod("operators.export")
    ctx = bpy.context
    ctx.view_layer.update()
    meshes = [o for o in ctx.view_layer.objects if o.type == "MESH"]
    return export.export_geometry(ctx.evaluated_depsgraph_get(), ctx.scene, ctx.view_layer,
                                  meshes if bake is None else bake)


def tri_normals(ex):
    p = ex.vertices[ex.triangles]
    n = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    return n / np.linalg.norm(n, axis=1, keepdims=True)


def test_bake_points_follow_cycles_corner_convention(fresh, mod):
    ob = grid_mesh("plane", n=3)
    ob.location = (1, 2, 3)
    ex = export_all(mod)
    me = ob.data
    assert len(ex.positions) == len(me.loops) == 36
    t = ex.targets[0]
    assert (t.start, t.stop, t.num_vertices) == (0, 36, 16)
    # Each corner: at its vertex (world space), with the face normal, on a triangle of its face.
    corner_vert = np.array([l.vertex_index for l in me.loops])
    verts = np.array([v.co for v in me.vertices]) + [1, 2, 3]
    np.testing.assert_allclose(ex.positions, verts[corner_vert])
    np.testing.assert_allclose(ex.normals, np.tile([0, 0, 1.0], (36, 1)), atol=1e-12)
    corner_face = np.repeat(np.arange(9), 4)
    assert (ex.triangle_face[ex.point_triangles] == corner_face).all()
    # the corner's vertex is one of the triangle's vertices; Cycles' first-triangle-wins rule
    assert all(corner_vert[i] in ex.triangles[ex.point_triangles[i]] for i in range(36))
    np.testing.assert_array_equal(ex.point_triangles[:4], [0, 0, 0, 1])


def test_smooth_faces_bake_with_split_normals(fresh, mod):
    bpy.ops.mesh.primitive_uv_sphere_add(segments=8, ring_count=4, radius=2.0, location=(1, 0, 0))
    ob = bpy.context.active_object
    ob.scale = (1, 1, -1)  # negative scale: normals still point out of the sphere
    bpy.ops.object.shade_smooth()
    ex = export_all(mod)
    radial = ex.positions - [1, 0, 0]
    radial /= np.linalg.norm(radial, axis=1, keepdims=True)
    nm = ob.matrix_world.inverted().transposed().to_3x3()
    expect = np.array([(nm @ c.vector).normalized() for c in ob.data.corner_normals])
    np.testing.assert_allclose(ex.normals, expect, atol=1e-6)
    assert np.all(np.einsum("ij,ij->i", ex.normals, radial) > 0.9)  # outwards, despite the mirror
    bpy.ops.object.shade_flat()
    ex = export_all(mod)
    assert np.all(np.einsum("ij,ij->i", ex.normals, radial) > 0.7)
    assert np.abs(ex.normals - radial).max() > 0.1


def test_modifiers_are_applied(fresh, mod):
    ob = grid_mesh("plane", n=1)
    arr = ob.modifiers.new("array", "ARRAY")
    arr.count = 3
    ex = export_all(mod, bake=[])
    assert len(ex.triangles) == 6 and np.ptp(ex.vertices[:, 0]) == pytest.approx(3.0)


def test_topology_changing_modifier_is_not_baked_but_lights(fresh, mod):
    ob = grid_mesh("plane", n=1)
    ob.modifiers.new("sub", "SUBSURF").levels = 1
    ex = export_all(mod)
    assert len(ex.triangles) == 8 and not ex.targets
    assert any("topology" in w for w in ex.warnings)


def test_deforming_modifier_is_baked(fresh, mod):
    ob = grid_mesh("plane", n=2)
    d = ob.modifiers.new("disp", "DISPLACE")
    d.strength = 0.5  # no texture: moves every vertex strength x (1 - midlevel 0.5) along its normal
    ex = export_all(mod)
    assert ex.targets and np.allclose(ex.positions[:, 2], 0.25)


def test_instances_with_negative_scale(fresh, mod):
    src = grid_mesh("src", n=1, link=False)
    coll = bpy.data.collections.new("props")
    coll.objects.link(src)  # not linked to the scene: only its instances render
    for i, scale in enumerate([(1, 1, 1), (1, 1, -1), (-2, 1, 1)]):
        e = bpy.data.objects.new(f"inst{i}", None)
        e.instance_type = "COLLECTION"
        e.instance_collection = coll
        e.matrix_world = Matrix.Translation((5 * i, 0, 1)) @ Matrix.Diagonal((*scale, 1))
        bpy.context.scene.collection.objects.link(e)
    ex = export_all(mod)
    assert len(ex.triangles) == 6 and ex.objects == 3 and not ex.targets
    n = tri_normals(ex)
    # Cycles' normal of a mirrored object is the inverse-transpose transform of its own: +Z, -Z, +Z.
    np.testing.assert_allclose(n[:, 2], [1, 1, -1, -1, 1, 1], atol=1e-12)
    np.testing.assert_allclose(np.ptp(ex.vertices[ex.triangles[4:]].reshape(-1, 3)[:, 0]), 2.0)


def test_negative_scale_bake_normal(fresh, mod):
    ob = grid_mesh("plane", n=1)
    ob.scale = (1, 1, -1)  # mirrored: Cycles' normal (inverse transpose) points down
    ex = export_all(mod)
    np.testing.assert_allclose(ex.normals, np.tile([0, 0, -1.0], (4, 1)), atol=1e-12)
    np.testing.assert_allclose(tri_normals(ex), np.tile([0, 0, -1.0], (2, 1)), atol=1e-12)


def test_hidden_from_render_is_excluded(fresh, mod):
    a = grid_mesh("a")
    b = grid_mesh("b", z=1)
    b.hide_render = True
    c = grid_mesh("c", z=2, link=False)
    coll = bpy.data.collections.new("hidden")
    bpy.context.scene.collection.children.link(coll)
    coll.objects.link(c)
    coll.hide_render = True
    ex = export_all(mod)
    assert ex.objects == 1 and np.all(ex.vertices[:, 2] == 0) and [t.object_name for t in ex.targets] == ["a"]


def test_curves_and_text_take_part(fresh, mod):
    bpy.ops.curve.primitive_bezier_circle_add()
    bpy.context.active_object.data.extrude = 0.1
    bpy.ops.object.text_add(location=(0, 0, 2))
    ex = export_all(mod, bake=[])
    # each once, although the depsgraph lists a curve both as itself and as the mesh it generates
    assert ex.objects == 2 and len(ex.triangles) > 10 and (ex.vertices[:, 2] == 2).any()


def test_material_albedo_and_emission(fresh, mod):
    mats = [material("m", (0.8, 0.6, 0.4), metallic=0.25, transmission=0.5),
            material("e", (0.2, 0.2, 0.2), emission=(1.0, 0.5, 0.25), strength=4.0)]
    diff = bpy.data.materials.new("d")
    diff.use_nodes = True
    nt = diff.node_tree
    nt.nodes.remove(nt.nodes["Principled BSDF"])
    dnode = nt.nodes.new("ShaderNodeBsdfDiffuse")
    dnode.inputs["Color"].default_value = (0.1, 0.2, 0.3, 1)
    nt.links.new(dnode.outputs[0], nt.nodes["Material Output"].inputs["Surface"])
    emis = bpy.data.materials.new("em")
    emis.use_nodes = True
    nt = emis.node_tree
    enode = nt.nodes.new("ShaderNodeEmission")
    enode.inputs["Color"].default_value = (1, 1, 0, 1)
    enode.inputs["Strength"].default_value = 3.0
    nt.links.new(enode.outputs[0], nt.nodes["Material Output"].inputs["Surface"])
    glass = bpy.data.materials.new("glassy")
    glass.use_nodes = True
    nt = glass.node_tree
    g = nt.nodes.new("ShaderNodeBsdfGlass")
    nt.links.new(g.outputs[0], nt.nodes["Material Output"].inputs["Surface"])
    ob = grid_mesh("p", n=6)  # 36 faces: material index = face % 6
    for m in mats + [diff, emis, glass]:
        ob.data.materials.append(m)
    ob.data.polygons.foreach_set("material_index", np.arange(36) % 6)
    ex = export_all(mod)
    face_refl = np.zeros((36, 3))
    face_emit = np.zeros((36, 3))
    face_refl[ex.triangle_face] = ex.reflectance
    face_emit[ex.triangle_face] = ex.emission
    np.testing.assert_allclose(face_refl[0], np.array([0.8, 0.6, 0.4]) * 0.75 * 0.5)
    np.testing.assert_allclose(face_emit[1], [4.0, 2.0, 1.0])
    np.testing.assert_allclose(face_refl[1], [0.2, 0.2, 0.2], rtol=1e-6)
    np.testing.assert_allclose(face_refl[2], [0.1, 0.2, 0.3], rtol=1e-6)
    np.testing.assert_allclose(face_emit[3], [3, 3, 0])
    np.testing.assert_allclose(face_refl[3], 0)
    np.testing.assert_allclose(face_refl[4], 0.8)  # the documented default
    assert sum("glassy" in w for w in ex.warnings) == 1
    np.testing.assert_allclose(face_refl[5], 0.8)  # no material in slot 6 -> index clamps to the last slot


def test_image_texture_averaged_per_face(fresh, mod):
    img = bpy.data.images.new("checker", 4, 4, float_buffer=True)
    px = np.zeros((4, 4, 4), dtype=np.float32)
    px[..., 3] = 1
    px[:, :2, 0] = 1.0  # left half red (u < 0.5), right half blue
    px[:, 2:, 2] = 1.0
    img.pixels.foreach_set(px.ravel())
    m = material("tex")
    nt = m.node_tree
    tex = nt.nodes.new("ShaderNodeTexImage")
    tex.image = img
    nt.links.new(tex.outputs["Color"], nt.nodes["Principled BSDF"].inputs["Base Color"])
    ob = grid_mesh("p", n=2, mat=m)
    ob.data.uv_layers.new(name="UVMap")
    uv = np.array([[(v.co.x + 0.5), (v.co.y + 0.5)] for v in (ob.data.vertices[l.vertex_index]
                                                               for l in ob.data.loops)], dtype=np.float32)
    ob.data.uv_layers["UVMap"].data.foreach_set("uv", uv.ravel())
    ex = export_all(mod)
    face_refl = np.zeros((4, 3))
    face_refl[ex.triangle_face] = ex.reflectance
    centers = np.array([p.center.x for p in ob.data.polygons])
    np.testing.assert_allclose(face_refl[centers < 0], [[1, 0, 0]] * 2, atol=1e-6)
    np.testing.assert_allclose(face_refl[centers > 0], [[0, 0, 1]] * 2, atol=1e-6)


def _light(name, kind, matrix, **props):
    ld = bpy.data.lights.new(name, kind)
    for k, v in props.items():
        setattr(ld, k, v)
    ob = bpy.data.objects.new(name, ld)
    ob.matrix_world = matrix
    bpy.context.scene.collection.objects.link(ob)
    return ob


def test_lights_in_world_space_with_raw_parameters(fresh, mod):
    lights = mod("operators.lights")
    rot = Matrix.Rotation(math.radians(90), 4, "X")  # local -Z -> world +Y
    _light("p", "POINT", Matrix.Translation((1, 2, 3)), energy=100, shadow_soft_size=0.3, color=(1, 0.5, 0.25))
    _light("s", "SPOT", Matrix.Translation((0, 0, 2)) @ rot, energy=50, spot_size=1.0, spot_blend=0.2)
    _light("u", "SUN", rot, energy=3.0, angle=0.1)
    has_exposure = hasattr(bpy.types.Light, "bl_rna") and "exposure" in bpy.types.Light.bl_rna.properties
    extra = {"exposure": 1.0} if has_exposure else {}  # Light.exposure is new in Blender 4.3
    _light("a", "AREA", Matrix.Translation((0, 0, 1)) @ Matrix.Diagonal((2, 3, 1, 1)),
           energy=40 if has_exposure else 80, shape="RECTANGLE", size=0.5, size_y=0.25, **extra)
    h = _light("h", "POINT", Matrix(), energy=10)
    h.hide_render = True
    ctx = bpy.context
    ctx.view_layer.update()
    warns = []
    out = {type(l).__name__: l for l in lights.export_lights(ctx.evaluated_depsgraph_get(), ctx.scene,
                                                             ctx.view_layer, warns.append)}
    assert sorted(out) == ["AreaLight", "PointLight", "SpotLight", "SunLight"]
    p, s, u, a = out["PointLight"], out["SpotLight"], out["SunLight"], out["AreaLight"]
    np.testing.assert_allclose(p.position, [1, 2, 3])
    np.testing.assert_allclose(p.power, [100, 50, 25])
    assert p.radius == pytest.approx(0.3)
    np.testing.assert_allclose(s.direction, [0, 1, 0], atol=1e-6)
    assert (s.spot_size, s.spot_blend) == (pytest.approx(1.0), pytest.approx(0.2))
    np.testing.assert_allclose(u.direction, [0, 1, 0], atol=1e-6)
    np.testing.assert_allclose(u.strength, [3, 3, 3])
    assert u.angle == pytest.approx(0.1)
    np.testing.assert_allclose(a.power, [80, 80, 80])  # exposure 1 doubles 40 W
    assert (a.shape, a.size_x, a.size_y) == ("RECTANGLE", pytest.approx(1.0), pytest.approx(0.75))
    np.testing.assert_allclose(a.axes, [[1, 0, 0], [0, 1, 0], [0, 0, -1]], atol=1e-12)


def test_world_background_colour_times_strength(fresh, mod):
    lights = mod("operators.lights")
    w = bpy.data.worlds.new("w")
    w.use_nodes = True
    bg = w.node_tree.nodes["Background"]
    bg.inputs["Color"].default_value = (0.2, 0.4, 0.6, 1)
    bg.inputs["Strength"].default_value = 2.0
    bpy.context.scene.world = w
    np.testing.assert_allclose(lights.export_world(bpy.context.scene, print), [0.4, 0.8, 1.2], rtol=1e-6)


def test_cameras_as_detectors(fresh, mod):
    detector = mod("operators.detector")
    scene = bpy.context.scene
    scene.render.resolution_x, scene.render.resolution_y, scene.render.resolution_percentage = 400, 200, 50
    cd = bpy.data.cameras.new("cam")
    cd.type, cd.ortho_scale, cd.shift_x, cd.sensor_fit = "ORTHO", 3.0, 0.1, "VERTICAL"
    cam = bpy.data.objects.new("cam", cd)
    cam.matrix_world = Matrix.Translation((0, -5, 1)) @ Matrix.Rotation(math.radians(90), 4, "X") @ \
        Matrix.Diagonal((2, 2, 2, 1))
    scene.collection.objects.link(cam)
    scene.camera = cam
    cam.location = (0, -5, 1)
    cam.keyframe_insert("location", frame=1)
    cam.location = (0, -9, 1)
    cam.keyframe_insert("location", frame=11)
    s = scene.radiosity
    ds = detector.export_detectors(bpy.context, s, print)
    assert len(ds) == 1
    d = ds[0]
    assert d.resolution == (200, 100) and d.projection == "ORTHO" and d.ortho_scale == 3.0
    assert d.shift_x == pytest.approx(0.1) and d.sensor_fit == "VERTICAL"
    np.testing.assert_allclose(d.rotation @ [0, 0, -1], [0, 1, 0], atol=1e-6)  # scale removed
    np.testing.assert_allclose(np.linalg.det(d.rotation), 1.0)
    scene.frame_set(5)
    s.use_camera_frames, s.camera_frame_start, s.camera_frame_end, s.camera_frame_step = True, 1, 11, 5
    ds = detector.export_detectors(bpy.context, s, print)
    np.testing.assert_allclose([c.position[1] for c in ds], [-5, -7, -9], atol=1e-6)
    assert sum(c.weight for c in ds) == pytest.approx(1.0)
    assert scene.frame_current == 5
    coll = bpy.data.collections.new("views")
    for i in range(2):
        o = bpy.data.objects.new(f"v{i}", bpy.data.cameras.new(f"v{i}"))
        coll.objects.link(o)
    s.use_camera_frames, s.camera_source, s.camera_collection = False, "COLLECTION", coll
    assert len(detector.export_detectors(bpy.context, s, print)) == 2


def test_metaball_and_geometry_nodes_instances(fresh, mod):
    bpy.ops.object.metaball_add(type="BALL")
    bpy.ops.mesh.primitive_cube_add(location=(3, 0, 0))
    cube = bpy.context.active_object
    ng = bpy.data.node_groups.new("inst", "GeometryNodeTree")
    ng.interface.new_socket("Geometry", in_out="INPUT", socket_type="NodeSocketGeometry")
    ng.interface.new_socket("Geometry", in_out="OUTPUT", socket_type="NodeSocketGeometry")
    gi, go = ng.nodes.new("NodeGroupInput"), ng.nodes.new("NodeGroupOutput")
    iop, ico = ng.nodes.new("GeometryNodeInstanceOnPoints"), ng.nodes.new("GeometryNodeMeshIcoSphere")
    ng.links.new(gi.outputs[0], iop.inputs["Points"])
    ng.links.new(ico.outputs["Mesh"], iop.inputs["Instance"])
    ng.links.new(iop.outputs[0], go.inputs[0])
    cube.modifiers.new("gn", "NODES").node_group = ng
    ex = export_all(mod)
    assert ex.objects == 1 + 8  # the metaball once, an ico sphere on each of the cube's 8 corners
    ico_tris = 20
    assert len(ex.triangles) > 8 * ico_tris
    corners = ex.vertices[:, 0] > 1.5
    assert np.ptp(ex.vertices[corners][:, 0]) > 2.0  # spread over the cube's corners (x = 2 .. 4)
    assert [t.object_name for t in ex.targets] == []  # the cube's own mesh became instances: not bakeable
    assert any("topology" in w for w in ex.warnings)


def test_export_reports_its_progress(fresh, mod):
    """Export runs on the main thread before the solve: a scene of many objects reports the share
    of instances done, rising from 0 to exactly 1 (the window manager's progress shows it)."""
    for k in range(250):
        ob = grid_mesh(f"tile{k}", n=1)
        ob.location = (k % 25, k // 25, 0)
    export = mod("operators.export")
    ctx = bpy.context
    ctx.view_layer.update()
    meshes = [o for o in ctx.view_layer.objects if o.type == "MESH"]
    seen = []
    ex = export.export_geometry(ctx.evaluated_depsgraph_get(), ctx.scene, ctx.view_layer, meshes,
                                progress=seen.append)
    assert ex.objects >= 250
    assert seen[0] == 0.0 and seen[-1] == 1.0
    assert all(a <= b for a, b in zip(seen, seen[1:]))
    assert 50 <= len(seen) <= 260  # about a hundred calls, not one per object
