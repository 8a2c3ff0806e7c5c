"""Refined-mesh output (scene.radiosity.output_mesh = 'REFINED'): new objects whose faces are the solved
elements, coloured by the final gather at their vertices."""
import json

import bmesh
import bpy
import numpy as np
import pytest
from bpy_extras.object_utils import world_to_camera_view
from mathutils import Vector

from bl_helpers import colors, configure, grid_mesh, lamp_over_floor, last_report, material, snapshot

EMIT = 5.0  # radiance of the emitters, W m^-2 sr^-1
LIGHT_Z, OCC_Z, LIGHT_HALF, OCC_HALF = 2.0, 1.0, 0.5, 0.3


def look_from(obj, position, target):
    obj.location = position
    obj.rotation_euler = (Vector(target) - Vector(position)).to_track_quat("-Z", "Y").to_euler()


def add_camera(position, target, res=(64, 48)):
    cam = bpy.data.objects.new("camera", bpy.data.cameras.new("camera"))
    bpy.context.scene.collection.objects.link(cam)
    look_from(cam, position, target)
    scene = bpy.context.scene
    scene.camera = cam
    scene.render.resolution_x, scene.render.resolution_y, scene.render.resolution_percentage = *res, 100
    return cam


def quad(name, cx, z, half, mat, down=True):
    ob = grid_mesh(name, n=1, size=2 * half, z=z, flip=down, mat=mat)
    ob.location.x = cx
    return ob


def shadow_scene(lamp="MESH"):
    """An 8 x 4 m floor quad (two triangles) with, at x = -2 and x = +2, a 1 m emissive square 2 m up
    (or, lamp="AREA", a 1 m square Area light of the same radiance, power L pi A) and a black 0.6 m
    square 1 m up casting a 1.2 m umbra-and-penumbra on it. The camera sees only the shadow at
    x = +2; nothing reflects (occluders and emitters are black), so the other half of the floor is
    needed by no camera pixel."""
    floor = grid_mesh("Floor", n=1, size=1.0, mat=material("grey", (0.5, 0.5, 0.5)), uv=True)
    floor.scale = (8.0, 4.0, 1.0)
    black = material("black", (0, 0, 0))
    glow = material("glow", (0, 0, 0), (1, 1, 1), EMIT)
    for cx in (-2.0, 2.0):
        if lamp == "AREA":
            data = bpy.data.lights.new(f"lamp{cx:+.0f}", "AREA")
            data.shape, data.size = "SQUARE", 2 * LIGHT_HALF
            data.energy = EMIT * np.pi * (2 * LIGHT_HALF) ** 2  # radiance P / (pi A), docs/cycles-units.md
            ob = bpy.data.objects.new(f"lamp{cx:+.0f}", data)
            ob.location = (cx, 0.0, LIGHT_Z)  # an area light shines along its -Z: down
            bpy.context.scene.collection.objects.link(ob)
        else:
            quad(f"lamp{cx:+.0f}", cx, LIGHT_Z, LIGHT_HALF, glow)
        quad(f"occluder{cx:+.0f}", cx, OCC_Z, OCC_HALF, black)
    cam = add_camera((2.0, -2.2, 3.2), (2.0, 0.0, 0.0))
    bpy.context.view_layer.update()
    for o in bpy.context.view_layer.objects:
        o.select_set(o == floor)
    return floor, cam


def rect_factor(p, x0, x1, y0, y1, z):
    """Form factor from a point p on the plane z = 0 (normal +Z) to the rectangle [x0,x1] x [y0,y1] at
    height z (Lambert's contour integral, exact)."""
    if x1 <= x0 or y1 <= y0:
        return 0.0
    poly = np.array([[x0, y0, z], [x1, y0, z], [x1, y1, z], [x0, y1, z]]) - p
    total = 0.0
    for i in range(4):
        a, b = poly[i], poly[(i + 1) % 4]
        c = np.cross(a, b)
        total += np.arccos(np.clip(a @ b / np.linalg.norm(a) / np.linalg.norm(b), -1, 1)) * c[2] / np.linalg.norm(c)
    return abs(total) / (2 * np.pi)


def analytic_lighting(x, y, cx=2.0):
    """Irradiance / pi on the floor under the emitter at cx: L x (form factor of its visible part).

    The occluder seen from (x, y) covers, in the emitter's plane, its square scaled by
    LIGHT_Z / OCC_Z about the point; both are axis-aligned, so the hidden part is a rectangle.
    The other emitter adds its unoccluded share (its own occluder hides none of it here)."""
    p = np.array([x, y, 0.0])
    k = LIGHT_Z / OCC_Z
    total = 0.0
    for c in (cx, -cx):
        lx0, lx1, ly0, ly1 = c - LIGHT_HALF, c + LIGHT_HALF, -LIGHT_HALF, LIGHT_HALF
        sx0, sx1 = x + k * (c - OCC_HALF - x), x + k * (c + OCC_HALF - x)
        sy0, sy1 = y + k * (-OCC_HALF - y), y + k * (OCC_HALF - y)
        hidden = rect_factor(p, max(lx0, sx0), min(lx1, sx1), max(ly0, sy0), min(ly1, sy1), LIGHT_Z)
        total += rect_factor(p, lx0, lx1, ly0, ly1, LIGHT_Z) - hidden
    return EMIT * total


def world_fan(obj):
    """(T, 3, 3) world-space triangles of a mesh object (polygons fanned from their first corner) and
    (T, 3) the loop index of each triangle corner."""
    me = obj.data
    m = np.array(obj.matrix_world)
    co = np.empty(len(me.vertices) * 3)
    me.vertices.foreach_get("co", co)
    co = co.reshape(-1, 3) @ m[:3, :3].T + m[:3, 3]
    loops = np.empty(len(me.loops), dtype=np.int64)
    me.loops.foreach_get("vertex_index", loops)
    corner = np.array([(p.loop_start, p.loop_start + k + 1, p.loop_start + k + 2)
                       for p in me.polygons for k in range(p.loop_total - 2)])
    return co[loops[corner]], corner


def corner_colors(obj, name="Radiosity"):
    """(L, 4) colour of every face corner (POINT-domain attributes read through the corner's vertex)."""
    c = colors(obj, name)
    if obj.data.color_attributes[name].domain == "CORNER":
        return c
    loops = np.empty(len(obj.data.loops), dtype=np.int64)
    obj.data.loops.foreach_get("vertex_index", loops)
    return c[loops]


def interpolate(tris, values, xy):
    """Linear interpolation of per-corner values (F, 3) at points xy (N, 2) on the plane z = 0."""
    a, b, c = tris[:, 0, :2], tris[:, 1, :2], tris[:, 2, :2]
    out = np.empty(len(xy))
    for i, q in enumerate(xy):
        d = (b[:, 1] - c[:, 1]) * (a[:, 0] - c[:, 0]) + (c[:, 0] - b[:, 0]) * (a[:, 1] - c[:, 1])
        l0 = ((b[:, 1] - c[:, 1]) * (q[0] - c[:, 0]) + (c[:, 0] - b[:, 0]) * (q[1] - c[:, 1])) / d
        l1 = ((c[:, 1] - a[:, 1]) * (q[0] - c[:, 0]) + (a[:, 0] - c[:, 0]) * (q[1] - c[:, 1])) / d
        l2 = 1 - l0 - l1
        f = np.flatnonzero((l0 >= -1e-9) & (l1 >= -1e-9) & (l2 >= -1e-9))[0]
        out[i] = l0[f] * values[f, 0] + l1[f] * values[f, 1] + l2[f] * values[f, 2]
    return out


PROFILE = np.column_stack([np.linspace(0.8, 3.2, 97), np.full(97, 0.05)])  # across the seen shadow


def bake_floor(output_mesh):
    configure(quantity="LIGHTING", use_importance=True, error_threshold=0.01, max_elements=20000,
              output_mesh=output_mesh, face_budget=6000)
    assert bpy.ops.radiosity.bake() == {"FINISHED"}


def profile_of(obj):
    tris, corner = world_fan(obj)
    return interpolate(tris, corner_colors(obj)[:, 0][corner], PROFILE), tris


def test_refined_floor_shows_the_shadow_where_the_camera_looks(fresh):
    floor, cam = shadow_scene()
    truth = np.array([analytic_lighting(x, y) for x, y in PROFILE])
    peak = truth.max()

    bake_floor("ORIGINAL")  # the floor's four vertices cannot show the shadow
    coarse = np.abs(profile_of(floor)[0] - truth).max() / peak
    assert coarse > 0.3

    bake_floor("REFINED")  # a new object, whose vertices can
    out = bpy.data.objects["Floor_radiosity"]
    assert [c.name for c in out.users_collection] == ["Radiosity Bake"]
    me = out.data
    assert all(p.loop_total == 3 for p in me.polygons)
    fine, tris = profile_of(out)
    err = np.abs(fine - truth).max() / peak
    print(f"profile across the shadow: max |error| {err:.2%} of the peak (original mesh: {coarse:.1%}), "
          f"rms {np.sqrt(np.mean((fine - truth) ** 2)) / peak:.2%}; {len(me.polygons)} faces")
    # a tenfold improvement is what separates showing the shadow from not showing it (measured
    # 1.87 % against 72.7 %); the 5 % bar is the next test's
    assert err < coarse / 10

    # importance: the shadow in view is meshed finer than its twin no camera needs (measured at
    # add277c: 3777 faces with the centroid in view, 911 outside, with 28 % of the floor's area in
    # view; the twin's half holds the solver's own leaves, which the refined mesh keeps, and no
    # further splits, as its importance is zero)
    cx = np.array([world_to_camera_view(bpy.context.scene, cam, Vector(c)) for c in tris.mean(axis=1)])
    inside = (cx[:, 0] >= 0) & (cx[:, 0] <= 1) & (cx[:, 1] >= 0) & (cx[:, 1] <= 1) & (cx[:, 2] > 0)
    print(f"faces inside the view {inside.sum()}, outside {(~inside).sum()}")
    assert inside.sum() > (~inside).sum()
    twin = tris.mean(axis=1)[:, 0] < 0
    assert twin.sum() < 0.5 * (~twin).sum()
    assert not any(a.name.startswith("Radiosity ") for a in me.attributes), "inspection is off by default"
    rep = last_report()["refined"]
    assert rep["faces"] == len(me.polygons) <= 6000 and rep["objects"] == ["Floor_radiosity"]
    assert len(floor.data.polygons) == 1 and len(floor.data.vertices) == 4  # the original is untouched


@pytest.mark.parametrize("lamp", ["MESH", "AREA"])
def test_refined_floor_profile_within_five_percent_of_the_peak(fresh, lamp):
    shadow_scene(lamp)
    truth = np.array([analytic_lighting(x, y) for x, y in PROFILE])
    bake_floor("REFINED")
    fine, _ = profile_of(bpy.data.objects["Floor_radiosity"])
    # the bar: the vertex colours follow the analytic profile within 5 % of its peak
    # (measured at add277c: 1.87 %, rms 0.49 %; before the final gather's rework in 854a235 it was
    # 4.9 % to 8 %, its own error at penumbra points)
    assert np.abs(fine - truth).max() < 0.05 * truth.max()


def subdivided_cube(name, cuts=2, size=1.0, location=(0.0, 0.0, 0.7), mats=()):
    """A cube of (cuts + 1)^2 quads a side with UVs; material slot k on the faces whose index % len = k."""
    me = bpy.data.meshes.new(name)
    bm = bmesh.new()
    bm.loops.layers.uv.new("UVMap")
    bmesh.ops.create_cube(bm, size=size, calc_uvs=True)
    bmesh.ops.subdivide_edges(bm, edges=bm.edges[:], cuts=cuts, use_grid_fill=True)
    bm.to_mesh(me)
    bm.free()
    for m in mats:
        me.materials.append(m)
    if mats:
        me.polygons.foreach_set("material_index", np.arange(len(me.polygons)) % len(mats))
    ob = bpy.data.objects.new(name, me)
    ob.location = location
    bpy.context.scene.collection.objects.link(ob)
    return ob


def cube_scene(**kw):
    grid_mesh("Floor", n=2, size=4.0, mat=material("grey", (0.5, 0.5, 0.5)))
    grid_mesh("lamp", n=1, size=0.6, z=2.5, flip=True, mat=material("glow", (0, 0, 0), (1, 1, 1), 20.0))
    cube = subdivided_cube("Cube", **kw)
    cam = add_camera((2.5, -2.5, 2.2), (0.0, 0.0, 0.6))
    bpy.context.view_layer.update()
    for o in bpy.context.view_layer.objects:
        o.select_set(o == cube)
    bpy.context.view_layer.objects.active = cube
    return cube, cam


def face_attr(me, name):
    a = me.attributes[name]
    assert a.domain == "FACE"
    out = np.empty(len(a.data), dtype=np.int32 if a.data_type == "INT" else np.float32)
    a.data.foreach_get("value", out)
    return out


def test_refined_cube_is_watertight_and_continuous(fresh):
    cube, _ = cube_scene()
    configure(use_importance=True, error_threshold=0.02, max_elements=3000, output_mesh="REFINED",
              face_budget=4000, domain="CORNER", use_inspection=True)
    assert bpy.ops.radiosity.bake() == {"FINISHED"}
    out = bpy.data.objects["Cube_radiosity"]
    me = out.data
    rep = last_report()["refined"]
    assert rep["t_junctions"] > 0, "no T-junctions: the test would not exercise the conforming step"
    bm = bmesh.new()
    bm.from_mesh(me)
    try:
        assert not any(e.is_boundary for e in bm.edges)
        assert all(e.is_manifold for e in bm.edges)
        assert all(len(f.verts) == 3 for f in bm.faces)
        assert len(bm.verts) - len(bm.edges) + len(bm.faces) == 2  # a closed genus-0 surface
        # the refined faces cover the cube's six unit sides, nothing more or less
        assert abs(sum(f.calc_area() for f in bm.faces) - 6.0) < 1e-5
        # across every edge between two faces of one side, both faces give its ends the same colour
        # within the larger of their error estimates
        col = corner_colors(out)[:, :3]
        err = face_attr(me, "Radiosity Error")
        worst = 0.0
        for e in bm.edges:
            f1, f2 = e.link_faces
            if f1.normal.dot(f2.normal) < 0.9999:
                continue  # a crease of the cube: the sides face different light
            for v in e.verts:
                c1 = next(l.index for l in f1.loops if l.vert == v)
                c2 = next(l.index for l in f2.loops if l.vert == v)
                jump = np.abs(col[c1] - col[c2]).max()
                worst = max(worst, jump / max(err[f1.index], err[f2.index], 1e-30))
        print(f"largest colour jump / error estimate across an edge: {worst:.3f}; {len(bm.faces)} faces, "
              f"{rep['t_junctions']} T-junctions resolved")
        assert worst <= 1.0
    finally:
        bm.free()
    level = face_attr(me, "Radiosity Level")
    imp = face_attr(me, "Radiosity Importance")
    assert level.min() >= 0 and level.max() >= 2 and 0 <= imp.min() and imp.max() <= 1 and imp.max() > 0


def fan_world(obj):
    """World triangles (T, 3, 3), their polygon (T,) and corner loops (T, 3) of a mesh object."""
    tris, corner = world_fan(obj)
    poly = np.repeat(np.arange(len(obj.data.polygons)), [p.loop_total - 2 for p in obj.data.polygons])
    return tris, poly, corner


def locate(tris, points):
    """For points (N, 3) on the surface: (N,) triangle holding each and (N, 3) barycentrics."""
    a, b, c = tris[:, 0], tris[:, 1], tris[:, 2]
    e0, e1 = b - a, c - a
    n = np.cross(e0, e1)
    out_t = np.empty(len(points), dtype=np.int64)
    out_b = np.empty((len(points), 3))
    for i, p in enumerate(points):
        d = p - a
        dist = np.abs(np.einsum("tc,tc->t", d, n)) / np.linalg.norm(n, axis=1)
        g00, g01, g11 = (e0 * e0).sum(1), (e0 * e1).sum(1), (e1 * e1).sum(1)
        d0, d1 = (d * e0).sum(1), (d * e1).sum(1)
        det = g00 * g11 - g01 * g01
        b1, b2 = (g11 * d0 - g01 * d1) / det, (g00 * d1 - g01 * d0) / det
        bary = np.stack([1 - b1 - b2, b1, b2], 1)
        ok = np.flatnonzero((bary.min(axis=1) > -1e-5) & (dist < 1e-5))
        assert len(ok), f"point {p} on no original triangle"
        out_t[i], out_b[i] = ok[0], bary[ok[0]]
    return out_t, out_b


def test_refined_mesh_keeps_uvs_materials_transform_and_parent(fresh):
    red, blue = material("red", (0.8, 0.2, 0.2)), material("blue", (0.2, 0.2, 0.8))
    cube, _ = cube_scene(cuts=1, mats=(red, blue))
    pivot = bpy.data.objects.new("pivot", None)
    bpy.context.scene.collection.objects.link(pivot)
    pivot.location, pivot.rotation_euler = (0.3, -0.2, 0.0), (0.0, 0.0, 0.4)
    cube.parent = pivot
    cube.scale = (-1.0, 1.0, 1.0)  # mirrored: the winding must follow
    bpy.context.view_layer.update()
    configure(output_mesh="REFINED", face_budget=3000, error_threshold=0.05)
    assert bpy.ops.radiosity.bake() == {"FINISHED"}
    out = bpy.data.objects["Cube_radiosity"]
    assert out.parent == pivot
    assert np.allclose(np.array(out.matrix_world), np.array(cube.matrix_world), atol=1e-6)
    assert [m.name for m in out.data.materials] == ["red", "blue"]
    assert len(out.data.polygons) > len(cube.data.polygons) * 2  # it was refined
    o_tris, o_poly, o_corner = fan_world(cube)
    r_tris, _, r_corner = fan_world(out)
    # every refined corner's UV is the original's UV interpolated at that point (float32 storage:
    # 1e-5 is ~100 ulp of a UV in [0, 1])
    o_uv = np.empty(len(cube.data.loops) * 2, dtype=np.float32)
    cube.data.uv_layers["UVMap"].data.foreach_get("uv", o_uv)
    r_uv = np.empty(len(out.data.loops) * 2, dtype=np.float32)
    out.data.uv_layers["UVMap"].data.foreach_get("uv", r_uv)
    o_uv, r_uv = o_uv.reshape(-1, 2), r_uv.reshape(-1, 2)
    centroid = r_tris.mean(axis=1)
    t, _ = locate(o_tris, centroid)
    # corners interpolated in the original triangle their face lies in (UV seams run along edges)
    tri_c = o_tris[t]
    bary = np.stack([locate(tri_c[i:i + 1], r_tris[i])[1] for i in range(len(t))])  # (F, 3, 3)
    expect = np.einsum("fkj,fjc->fkc", bary, o_uv[o_corner[t]])
    assert np.abs(r_uv[r_corner] - expect).max() < 1e-5
    # materials and orientation follow the original face
    mat_o = np.array([p.material_index for p in cube.data.polygons])
    mat_r = np.array([p.material_index for p in out.data.polygons])
    assert np.array_equal(mat_r, mat_o[o_poly[t]])
    n_o = np.cross(tri_c[:, 1] - tri_c[:, 0], tri_c[:, 2] - tri_c[:, 0])
    n_r = np.cross(r_tris[:, 1] - r_tris[:, 0], r_tris[:, 2] - r_tris[:, 0])
    assert (np.einsum("fc,fc->f", n_o, n_r) > 0).all()


def test_importance_is_zero_where_no_camera_can_reach(fresh):
    floor = grid_mesh("Floor", n=2, size=4.0, mat=material("grey", (0.5, 0.5, 0.5)))
    grid_mesh("lamp", n=1, size=0.6, z=2.0, flip=True, mat=material("glow", (0, 0, 0), (1, 1, 1), 20.0))
    # a closed box beside the floor with its faces turned inward: its baked (front) side is its
    # inside, which no chain of reflections from the camera reaches
    box = subdivided_cube("Box", cuts=1, location=(4.0, 0.0, 0.6), mats=(material("white", (0.7, 0.7, 0.7)),))
    bm = bmesh.new()
    bm.from_mesh(box.data)
    bmesh.ops.reverse_faces(bm, faces=bm.faces[:])
    bm.to_mesh(box.data)
    bm.free()
    add_camera((0.0, -3.0, 2.5), (0.0, 0.0, 0.0))
    bpy.context.view_layer.update()
    configure(use_importance=True, error_threshold=0.05, max_elements=2000, output_mesh="REFINED",
              face_budget=3000, use_inspection=True, selection="ALL")
    assert bpy.ops.radiosity.bake() == {"FINISHED"}
    box_imp = face_attr(bpy.data.objects["Box_radiosity"].data, "Radiosity Importance")
    floor_imp = face_attr(bpy.data.objects["Floor_radiosity"].data, "Radiosity Importance")
    assert np.all(box_imp == 0.0)  # exactly: the importance system has no path into the box
    assert floor_imp.max() == 1.0 and (floor_imp > 0).mean() > 0.5
    for name in ("Radiosity Level", "Radiosity Error"):
        assert name in bpy.data.objects["Box_radiosity"].data.attributes
    assert len(floor.data.attributes) == len(bpy.data.meshes["Floor"].attributes)


def test_rebake_replaces_only_our_refined_objects(fresh, tmp_path):
    floor, _ = lamp_over_floor()
    foreign = bpy.data.objects.new("floor_radiosity", bpy.data.meshes.new("mine"))
    bpy.context.scene.collection.objects.link(foreign)
    for o in bpy.context.view_layer.objects:
        o.select_set(o == floor)
    report = tmp_path / "report.json"
    configure(output_mesh="REFINED", face_budget=2000, hide_original=True, report_path=str(report))
    assert bpy.ops.radiosity.bake() == {"FINISHED"}
    ours = [o for o in bpy.data.objects if o.get("radiosity_bake_source")]
    assert [o.name for o in ours] == ["floor_radiosity.001"] and floor.hide_render
    assert any("did not make" in w for w in last_report()["warnings"])
    first = json.loads(report.read_text())["export"]
    names = sorted(o.name for o in bpy.data.objects)
    # again: the old refined object goes, a new one comes; the user's object and the hidden
    # original are untouched, and neither the refined object nor the hiding changes what is baked
    assert bpy.ops.radiosity.bake() == {"FINISHED"}
    ours = [o for o in bpy.data.objects if o.get("radiosity_bake_source")]
    assert len(ours) == 1 and sorted(o.name for o in bpy.data.objects) == names
    again = json.loads(report.read_text())["export"]
    assert (again["objects"], again["triangles"], again["points"]) == \
        (first["objects"], first["triangles"], first["points"]) == (["floor"], first["triangles"], 16)
    assert foreign.data.name == "mine" and len(foreign.data.vertices) == 0 and foreign.get("radiosity_bake_source") is None
    configure(output_mesh="REFINED", face_budget=2000, hide_original=False)
    assert bpy.ops.radiosity.bake() == {"FINISHED"}
    assert not floor.hide_render


def test_cli_refined_output_with_inspection(fresh, mod, capsys):
    floor, _ = lamp_over_floor()
    configure()
    code = mod("operators.cli").handler(["--output-mesh", "refined", "--face-budget", "300", "--inspect",
                                         "--no-importance", "--error", "0.01", "--quiet"])
    assert code == 0, capsys.readouterr().err
    me = bpy.data.objects["floor_radiosity"].data
    assert {"Radiosity Importance", "Radiosity Level", "Radiosity Error"} <= set(me.attributes.keys())
    rep = last_report()["refined"]
    assert len(me.polygons) <= 300 and rep["max_faces"] == 300
    assert rep["budget_reached"]  # the lamp's falloff asks for more than 300 faces at error 0.01
    assert any("face budget of 300 reached" in w for w in last_report()["warnings"])


def test_smooth_faces_are_shaded_with_their_split_normals(fresh):
    """A smooth UV sphere under a sun (angle 0, black world, nothing else): every bake point's value
    is albedo x S x cos / pi with its normal, so the refined mesh's colour at an original vertex
    must equal the original bake's there (same point, same split normal), while the facet normal
    would be off by the facets' angle (16 segments: up to ~11 degrees)."""
    me = bpy.data.meshes.new("Ball")
    bm = bmesh.new()
    bmesh.ops.create_uvsphere(bm, u_segments=16, v_segments=8, radius=1.0)
    for f in bm.faces:
        f.smooth = True
    bm.to_mesh(me)
    bm.free()
    me.materials.append(material("white", (0.8, 0.8, 0.8)))
    ball = bpy.data.objects.new("Ball", me)
    bpy.context.scene.collection.objects.link(ball)
    sun = bpy.data.objects.new("sun", bpy.data.lights.new("sun", "SUN"))
    sun.data.energy, sun.data.angle = 3.0, 0.0
    sun.rotation_euler = (0.7, 0.2, 0.0)
    bpy.context.scene.collection.objects.link(sun)
    bpy.context.view_layer.update()
    configure(output_mesh="ORIGINAL", error_threshold=0.1)
    assert bpy.ops.radiosity.bake() == {"FINISHED"}
    original = colors(ball)[:, :3]
    configure(output_mesh="REFINED", face_budget=600, error_threshold=0.1)
    assert bpy.ops.radiosity.bake() == {"FINISHED"}
    out = bpy.data.objects["Ball_radiosity"]
    assert all(p.use_smooth for p in out.data.polygons)
    co_o = np.array([v.co for v in me.vertices])
    co_r = np.array([v.co for v in out.data.vertices])
    match = np.array([np.argmin(np.linalg.norm(co_r - c, axis=1)) for c in co_o])
    assert np.linalg.norm(co_r[match] - co_o, axis=1).max() < 1e-5  # every original vertex is kept
    refined = colors(out)[:, :3][match]
    # 1e-4 of the brightest value: the same computation at the same point, up to float32 storage
    assert np.abs(refined - original).max() < 1e-4 * original.max()


class _Layout:
    """Stands in for UILayout (no window in background mode): records properties and labels drawn."""

    def __init__(self, log):
        self.__dict__["log"] = log

    def __setattr__(self, name, value):
        pass

    def __getattr__(self, name):
        def call(*args, **kw):
            if name == "prop":
                self.log.append(args[1])
            elif name == "label":
                self.log.append(kw.get("text", ""))
            return _Layout(self.log)
        return call


def test_panel_shows_refined_settings_and_figures(fresh):
    s = bpy.context.scene.radiosity
    assert (s.output_mesh, s.use_inspection, s.hide_original) == ("ORIGINAL", False, False)

    class Self:
        layout = _Layout([])

    bpy.types.RENDER_PT_radiosity_bake.draw(Self(), bpy.context)
    assert "output_mesh" in Self.layout.log and "face_budget" not in Self.layout.log
    s.output_mesh = "REFINED"
    s.last_report = json.dumps({"seconds": 1.0, "objects": 1, "points": 4,
                                "refined": {"faces": 1234, "budget_reached": True}})
    Self.layout = _Layout([])
    bpy.types.RENDER_PT_radiosity_bake.draw(Self(), bpy.context)
    assert {"face_budget", "use_inspection", "hide_original"} <= set(Self.layout.log)
    assert "1,234 faces (budget reached)" in Self.layout.log
    s.target = "TEXTURE"  # refined meshes carry colour attributes: a clear error, nothing written
    floor, _ = lamp_over_floor(uv=True)
    configure(output_mesh="REFINED", target="TEXTURE")
    with pytest.raises(RuntimeError, match="set Target to Color Attribute"):
        bpy.ops.radiosity.bake()
    assert "floor_radiosity" not in bpy.data.objects


def test_undo_removes_the_refined_objects_and_unhides_the_original(fresh):
    floor, _ = lamp_over_floor()
    configure(output_mesh="REFINED", face_budget=500, hide_original=True)
    bpy.ops.ed.undo_push(message="scene built")  # the undo stack's first step cannot be undone to
    bpy.ops.ed.undo_push(message="before bake")
    before = snapshot()
    assert bpy.ops.radiosity.bake() == {"FINISHED"}
    assert "floor_radiosity" in bpy.data.objects and bpy.data.objects["floor"].hide_render
    bpy.ops.ed.undo()
    assert snapshot() == before
    assert "floor_radiosity" not in bpy.data.objects and "Radiosity Bake" not in bpy.data.collections
    assert not bpy.data.objects["floor"].hide_render
