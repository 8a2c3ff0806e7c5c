"""Texture (lightmap) bakes: accuracy against closed forms and Cycles, seams, files, UVs, preview.

Tolerances: the plane's 1 % and the seams' 2 % are the issue's bars; the texel values come from
the quadratic interpolant over gathered nodes (solver/lightmap.py) and a 3 x 3 box filter, so
both check the interpolation and the filter, not only the gather.
"""
import json
import math
import os

import bpy
import numpy as np
import pytest

from bl_helpers import configure, grid_mesh, lamp_over_floor, material

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
CORNELL_REF = os.path.join(ROOT, "tests", "data", "texture", "cornell_texture_256.npz")


def pixels(img):
    w, h = img.size
    px = np.empty(w * h * 4, dtype=np.float32)
    img.pixels.foreach_get(px)
    return px.reshape(h, w, 4)


def select_only(*objs):
    for o in bpy.context.view_layer.objects:
        o.select_set(o in objs)


def bilinear(img, uv):
    """Blender's bilinear lookup of (H, W, C) at uv (N, 2): texel centres at (i + 0.5) / size."""
    h, w = img.shape[:2]
    x, y = uv[:, 0] * w - 0.5, uv[:, 1] * h - 0.5
    x0, y0 = np.floor(x).astype(int), np.floor(y).astype(int)
    fx, fy = x - x0, y - y0
    out = 0.0
    for dx, dy, wt in ((0, 0, (1 - fx) * (1 - fy)), (1, 0, fx * (1 - fy)), (0, 1, (1 - fx) * fy), (1, 1, fx * fy)):
        xi, yi = np.clip(x0 + dx, 0, w - 1), np.clip(y0 + dy, 0, h - 1)
        out = out + wt[:, None] * img[yi, xi]
    return out


def test_plane_under_square_emitter_matches_the_exact_form_factor(fresh, mod):
    """Irradiance / pi under a square of radiance L is L * F(point -> square), F by Lambert's contour."""
    ff = mod("solver.formfactor")
    floor, lamp = lamp_over_floor(n=4, uv=True)  # floor 2 x 2 m, UV = (x, y) / 2 + 0.5; lamp 0.5 m at z = 1
    select_only(floor)
    size = 64
    configure(target="TEXTURE", quantity="LIGHTING", texture_size=size, texture_margin=2)
    assert bpy.ops.radiosity.bake() == {"FINISHED"}
    px = pixels(bpy.data.images["floor_Radiosity"])
    assert (px[..., 3] == 1).all()  # the UVs cover the whole image
    c = (np.arange(size) + 0.5) / size * 2.0 - 1.0
    X, Y = np.meshgrid(c, c, indexing="xy")  # texel (x, y) -> floor point; row y of the image is Y
    pts = np.stack([X.ravel(), Y.ravel(), np.zeros(X.size)], axis=1)
    square = np.array([[-0.25, -0.25, 1.0], [0.25, -0.25, 1.0], [0.25, 0.25, 1.0], [-0.25, 0.25, 1.0]])
    f = ff.point_polygon(pts, np.tile([0.0, 0.0, 1.0], (len(pts), 1)), np.repeat(square[None], len(pts), 0))
    exact = 5.0 * f  # lamp radiance: Emission Color 1 x Strength 5
    got = px[..., :3].reshape(-1, 3)
    rel = np.abs(got / exact[:, None] - 1)
    print(f"plane {size}^2: max relative error {rel.max() * 100:.3f} % over {len(rel)} texels, "
          f"{json.loads(bpy.context.scene.radiosity.last_report)['texture']}")
    assert rel.max() <= 0.01


def seamed_cube(cells=5, seed=3):
    """A 1 m cube, 2 x 2 quads a face, every quad its own UV island in a cells x cells grid,
    rotated by a random multiple of 90 degrees: 24 islands, a seam on every edge."""
    import bmesh

    bm = bmesh.new()
    bmesh.ops.create_cube(bm, size=1.0)
    bmesh.ops.subdivide_edges(bm, edges=bm.edges[:], cuts=1, use_grid_fill=True)
    me = bpy.data.meshes.new("cube")
    bm.to_mesh(me)
    bm.free()
    rng = np.random.default_rng(seed)
    pad = 0.08 / cells
    side = 1.0 / cells - 2 * pad
    square = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], dtype=float)
    uv = np.zeros((len(me.loops), 2))
    for k, poly in enumerate(me.polygons):
        cx, cy = k % cells, k // cells
        corners = np.roll(square, int(rng.integers(4)), axis=0)
        origin = np.array([cx / cells + pad, cy / cells + pad])
        for j, li in enumerate(poly.loop_indices):
            uv[li] = origin + corners[j] * side
    layer = me.uv_layers.new(name="UVMap")
    layer.data.foreach_set("uv", uv.astype(np.float32).ravel())
    me.materials.append(material("cube grey", (0.6, 0.6, 0.6)))
    ob = bpy.data.objects.new("cube", me)
    bpy.context.scene.collection.objects.link(ob)
    return ob, uv, cells, pad, side


def test_seams_agree_after_dilation_and_no_covered_texel_is_black(fresh):
    cube, uv, cells, pad, side = seamed_cube()
    light = bpy.data.lights.new("corner", "POINT")
    light.energy = 2000.0
    lob = bpy.data.objects.new("corner", light)
    lob.location = (2.5, -2.0, 3.0)  # off one corner: three faces lit directly
    bpy.context.scene.collection.objects.link(lob)
    world = bpy.data.worlds.new("grey")
    world.use_nodes = True
    world.node_tree.nodes["Background"].inputs["Color"].default_value = (0.05, 0.05, 0.05, 1.0)
    bpy.context.scene.world = world  # the faces turned away see only the world
    bpy.context.view_layer.update()
    select_only(cube)
    size = 256
    configure(target="TEXTURE", quantity="LIGHTING", texture_size=size, texture_margin=16)
    assert bpy.ops.radiosity.bake() == {"FINISHED"}
    img = pixels(bpy.data.images["cube_Radiosity"])
    me = cube.data
    # covered texels: centres inside an island square
    c = (np.arange(size) + 0.5) / size
    X, Y = np.meshgrid(c, c, indexing="xy")
    fx, fy = X * cells % 1.0 * (1.0 / cells), Y * cells % 1.0 * (1.0 / cells)
    inside = (fx > pad) & (fx < pad + side) & (fy > pad) & (fy < pad + side)
    inside &= (np.floor(X * cells) + cells * np.floor(Y * cells)) < len(me.polygons)
    assert inside.sum() > 0.5 * len(me.polygons) * (side * size) ** 2
    lum = img[..., :3].mean(axis=2)
    assert (lum[inside] > 0).all(), f"{int((lum[inside] <= 0).sum())} covered texels are black"
    # every edge between two coplanar quads is a seam: compare both sides along it
    normals = np.array([p.normal[:] for p in me.polygons])
    loops_of = {}
    for p in me.polygons:
        for li in p.loop_indices:
            loops_of[(p.index, me.loops[li].vertex_index)] = li
    edge_faces = {}
    for p in me.polygons:
        for key in p.edge_keys:
            edge_faces.setdefault(key, []).append(p.index)
    t = np.linspace(0.1, 0.9, 9)
    worst, seams = 0.0, 0
    for (a, b), faces in edge_faces.items():
        f1, f2 = faces
        if np.dot(normals[f1], normals[f2]) < 0.999:
            continue  # a cube edge: the lighting really differs across it
        seams += 1
        sides = []
        for f in (f1, f2):
            ua, ub = uv[loops_of[(f, a)]], uv[loops_of[(f, b)]]
            sides.append(bilinear(img[..., :3], ua[None] + t[:, None] * (ub - ua)[None]))
        rel = np.abs(sides[0] - sides[1]) / np.maximum(np.maximum(sides[0], sides[1]), 1e-12)
        worst = max(worst, float(rel.max()))
    print(f"seams: {seams} coplanar seams, worst disagreement {worst * 100:.2f} %")
    assert seams == 24
    assert worst <= 0.02


def test_saved_exr_round_trips_its_floats(fresh, tmp_path):
    floor, lamp = lamp_over_floor(n=2, uv=True)
    select_only(floor)
    for fmt, tol in (("EXR_FULL", 0.0), ("EXR_HALF", 1e-3)):
        configure(target="TEXTURE", quantity="LIGHTING", texture_size=16, texture_margin=2, texture_output=fmt,
                  texture_folder=str(tmp_path / fmt), attribute_name=fmt)
        assert bpy.ops.radiosity.bake() == {"FINISHED"}
        baked = bpy.data.images[f"floor_{fmt}"]
        path = tmp_path / fmt / f"floor_{fmt}.exr"
        assert path.exists()
        back = bpy.data.images.load(str(path))
        a, b = pixels(baked), pixels(back)
        assert a.shape == b.shape and a[..., :3].max() > 0
        np.testing.assert_allclose(b, a, rtol=tol, atol=1e-6 if tol else 0.0)
        assert bpy.ops.radiosity.bake() == {"FINISHED"}  # our own file: re-baking overwrites it
    foreign = tmp_path / "EXR_FULL" / "floor_Other.exr"
    foreign.write_bytes(b"not ours")
    configure(target="TEXTURE", texture_size=16, texture_output="EXR_FULL", texture_folder=str(tmp_path / "EXR_FULL"),
              attribute_name="Other")
    with pytest.raises(RuntimeError, match="Radiosity Bake did not write it"):
        bpy.ops.radiosity.bake()
    assert foreign.read_bytes() == b"not ours" and "floor_Other" not in bpy.data.images


def srgb(x):
    x = np.clip(x, 0.0, 1.0)
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * x ** (1 / 2.4) - 0.055)


def test_png_of_hdr_values_is_view_transformed_not_wrapped(fresh, tmp_path):
    floor = grid_mesh("floor", n=2, size=2.0, mat=material("white", (0.8, 0.8, 0.8)), uv=True)
    grid_mesh("lamp", n=1, size=0.5, z=0.3, flip=True, mat=material("hot", (0, 0, 0), (1, 1, 1), 40.0))
    bpy.context.view_layer.update()
    select_only(floor)
    scene = bpy.context.scene
    scene.view_settings.view_transform = "Standard"
    scene.view_settings.look = "None"
    scene.view_settings.exposure = 0.0
    scene.view_settings.gamma = 1.0
    configure(target="TEXTURE", quantity="COMBINED", texture_size=32, texture_margin=2, texture_output="PNG",
              texture_folder=str(tmp_path))
    assert bpy.ops.radiosity.bake() == {"FINISHED"}
    hdr = pixels(bpy.data.images["floor_Radiosity"])[..., :3]
    assert hdr.max() > 2.0 and hdr.min() < 0.5  # HDR in the middle, dim at the edges
    png = bpy.data.images.load(str(tmp_path / "floor_Radiosity.png"))
    assert png.depth == 32 and not png.is_float  # 8 bits x RGBA
    got = pixels(png)[..., :3]
    # Standard view transform: sRGB encoding of the clipped value; values > 1 stay white
    np.testing.assert_allclose(got, srgb(hdr), atol=1.5 / 255)
    assert (got[hdr > 1.0] > 254 / 255).all()


def test_missing_uv_map_made_by_blender_unwrap_without_touching_others(fresh):
    floor, lamp = lamp_over_floor(n=2)  # no UV maps
    select_only(floor)
    configure(target="TEXTURE", texture_size=16, texture_unwrap="NONE")
    with pytest.raises(RuntimeError, match="object 'floor' has no UV map"):
        bpy.ops.radiosity.bake()
    assert len(floor.data.uv_layers) == 0
    for method in ("SMART", "LIGHTMAP"):
        configure(target="TEXTURE", texture_size=16, texture_unwrap=method)
        assert bpy.ops.radiosity.bake() == {"FINISHED"}
        assert [l.name for l in floor.data.uv_layers] == ["RadiosityUV"]
        uv = np.empty(len(floor.data.loops) * 2, dtype=np.float32)
        floor.data.uv_layers["RadiosityUV"].data.foreach_get("uv", uv)
        assert uv.min() >= 0 and uv.max() <= 1 and np.ptp(uv) > 0.5
        assert pixels(bpy.data.images["floor_Radiosity"])[..., 3].mean() > 0.3
        floor.data.uv_layers.remove(floor.data.uv_layers["RadiosityUV"])
    # an object that has a UV map keeps exactly its own maps
    other = grid_mesh("other", n=2, size=1.0, z=-0.5, uv=True)
    bpy.context.view_layer.update()
    select_only(other)
    assert bpy.ops.radiosity.bake() == {"FINISHED"}
    assert [l.name for l in other.data.uv_layers] == ["UVMap"]


def test_atlas_holds_every_object_and_preview_leaves_materials_alone(fresh):
    a = grid_mesh("a", n=2, size=1.0, mat=material("ma"), uv=True)
    b = grid_mesh("b", n=2, size=1.0, mat=material("mb"), uv=True)
    b.location.x = 1.2
    for ob, u0 in ((a, 0.0), (b, 0.5)):  # side by side in the atlas
        layer = ob.data.uv_layers["UVMap"]
        uv = np.empty(len(ob.data.loops) * 2, dtype=np.float32)
        layer.data.foreach_get("uv", uv)
        uv = uv.reshape(-1, 2)
        uv[:, 0] = u0 + uv[:, 0] * 0.5
        layer.data.foreach_set("uv", uv.ravel())
    grid_mesh("lamp", n=1, size=0.5, z=1.0, flip=True, mat=material("glow", (0, 0, 0), (1, 1, 1), 5.0))
    bpy.context.view_layer.update()
    select_only(a, b)
    configure(target="TEXTURE", texture_size=32, texture_margin=0, use_texture_atlas=True, use_preview_material=True)
    assert bpy.ops.radiosity.bake() == {"FINISHED"}
    atlas = bpy.data.images["Radiosity_atlas"]
    px = pixels(atlas)
    assert (px[:, :16, 3] == 1).all() and (px[:, 16:, 3] == 1).all()
    assert px[:, :16, :3].max() > 0 and px[:, 16:, :3].max() > 0
    assert "a_Radiosity" not in bpy.data.images
    for ob, name in ((a, "ma"), (b, "mb")):
        assert [m.name for m in ob.data.materials] == [name]  # the mesh's own materials
        slot = ob.material_slots[0]
        assert slot.link == "OBJECT" and slot.material.name == "Radiosity_atlas Preview"
        tex = [n for n in slot.material.node_tree.nodes if n.bl_idname == "ShaderNodeTexImage"]
        assert tex[0].image == atlas
    bpy.context.scene.radiosity.use_preview_material = False
    for ob, name in ((a, "ma"), (b, "mb")):
        assert ob.material_slots[0].link == "DATA" and ob.material_slots[0].material.name == name


def test_cli_texture_flags_write_files(fresh, mod, tmp_path, capsys):
    handler = mod("operators.cli").handler
    floor, lamp = lamp_over_floor(n=2, uv=True)
    select_only(floor)
    configure()
    code = handler(["--target", "texture", "--size", "16", "--margin", "3", "--format", "exr", "--outdir",
                    str(tmp_path), "--quiet"])
    assert code == 0, capsys.readouterr().err
    s = bpy.context.scene.radiosity
    assert (s.texture_size, s.texture_margin, s.texture_output) == (16, 3, "EXR_FULL")
    assert (tmp_path / "floor_Radiosity.exr").exists()
    assert handler(["--target", "texture", "--margin", "99"]) == 1


def test_texture_bakes_gather_where_no_camera_looks(fresh):
    """A camera sees only part of the floor, importance on: a texture bake still gathers every
    texel (its lightmap nodes go where gathered values change, and element values change in
    steps at every element edge), and its report says so."""
    floor, lamp = lamp_over_floor(n=2, uv=True)
    cam = bpy.data.objects.new("cam", bpy.data.cameras.new("cam"))
    bpy.context.scene.collection.objects.link(cam)
    cam.location = (0.5, 0.5, 0.6)  # straight down at one corner of the floor
    bpy.context.scene.camera = cam
    bpy.context.view_layer.update()
    select_only(floor)
    configure(target="TEXTURE", quantity="LIGHTING", texture_size=16, texture_margin=2, use_importance=True,
              gather_unseen=False)
    assert bpy.ops.radiosity.bake() == {"FINISHED"}
    summary = json.loads(bpy.context.scene.radiosity.last_report)
    assert summary["use_importance"] and summary["gather_unseen"]
    assert not any("no camera sees" in str(x) for x in summary["skipped"]), summary["skipped"]


SLOW = pytest.mark.skipif(
    not os.environ.get("RADIOSITY_SLOW_TESTS"),
    reason="slow (seven 256^2 lightmaps: ~70k gathered points and their partners at edges plus the solve, ~3 min "
           "on two cores); run `make test-lightmaps`. Measured 2026-12-19 01:15 UTC at error 0.05 (0.01 in today's scale): 1.31 % "
           "noise-corrected relative RMS (raw 9.50 %, the 2 x 128-spp reference's own noise 9.41 %; floor 1.81 %, "
           "ceiling 1.78 %, tall block 1.60 %, the others 0-1.3 %; 156 s) against the 2 % bar: met. On 2026-12-18 "
           "2.59 % (whole-texel boxes), 2.07 % (Cycles' half-texel footprint), 1.91 % (first-shot pieces), 1.49 % "
           "(points near a concave edge coupled; 344 s on one core)")


@SLOW
def test_cornell_lightmaps_agree_with_a_cycles_image_bake(fresh):
    """256^2 per object vs a Cycles image bake (tests/references/make_texture_reference.py).

    The reference is the mean of two Cycles bakes with different seeds; half their difference has
    the same per-texel noise as the mean, and that noise is subtracted in quadrature:
    rms(ours - ref)^2 = err^2 + noise^2. Texels darker than 5 % of the object's mean
    (the floor under the blocks) are left out of the relative measure (lightmap_error)."""
    from tests.scenes.cornell_bpy import build_cornell
    from tests.scenes.cornell_uv import lightmap_error

    ref = np.load(CORNELL_REF)
    params = json.loads(str(ref["params"]))
    objs = build_cornell(bpy.context.scene)
    names = [str(n) for n in ref["object_names"]]
    for n in names:
        me = objs[n].data
        layer = me.uv_layers.new(name="UVMap")
        layer.data.foreach_set("uv", ref[f"{n}_uv"].ravel())
    select_only(*[objs[n] for n in names])
    configure(target="TEXTURE", quantity="COMBINED", texture_size=int(ref["size"]), texture_margin=0,
              use_importance=False, error_threshold=0.01, max_elements=500_000, time_limit=0.0)
    assert bpy.ops.radiosity.bake() == {"FINISHED"}
    lines, sums = [], np.zeros(3)
    for n in names:
        ours = pixels(bpy.data.images[f"{n}_Radiosity"])
        mask = ref[f"{n}_mask"] & (ours[..., 3] == 1)
        raw, sig, err, count = lightmap_error(ours[..., :3], ref[f"{n}_combined"], ref[f"{n}_noise"], mask)
        sums += np.array([raw ** 2, sig ** 2, 1.0]) * count
        lines.append(f"{n}: raw {raw * 100:.2f} %, ref noise {sig * 100:.2f} %, corrected {err * 100:.2f} % "
                     f"({count} values)")
    raw, sig = math.sqrt(sums[0] / sums[2]), math.sqrt(sums[1] / sums[2])
    total = math.sqrt(max(raw ** 2 - sig ** 2, 0.0))
    rep = json.loads(bpy.context.scene.radiosity.last_report)
    print(f"Cornell 256^2 vs Cycles {params['samples']} spp: raw {raw * 100:.2f} %, reference noise "
          f"{sig * 100:.2f} %, corrected {total * 100:.2f} %; {rep['seconds']} s, {rep['texture']}\n  "
          + "\n  ".join(lines))
    assert total <= 0.02, lines


def test_cancel_during_the_lightmap_stage_writes_nothing(fresh, mod):
    """The modal path cancelled while the worker gathers lightmap nodes: no image, no UV map."""
    job = mod("operators.job")
    floor, lamp = lamp_over_floor(n=2, uv=True)
    select_only(floor)
    props = configure(target="TEXTURE", texture_size=512, texture_node_spacing=2.0)
    images = sorted(i.name for i in bpy.data.images)
    j = job.prepare(bpy.context, props)
    j.start()
    for _ in range(3000):
        if any(ev.stage == "texture" for ev in j.poll()):
            break
        j.wait(0.01)
    else:
        pytest.fail("the lightmap stage never started")
    j.cancel()
    assert j.wait(20.0), "the lightmap stage did not honour the cancel token within 20 s"
    assert j.cancelled
    with pytest.raises(job.BakeError, match="cancelled"):
        job.finish(bpy.context, props, j)
    assert sorted(i.name for i in bpy.data.images) == images
