"""Never lose data, and fail clearly on bad input (issue 6), through the installed add-on.

"Unchanged" is checked on saved .blend files: the scene is saved before the bake and again after
it was cancelled (or its image writes failed), and the two files must hold the same blocks with
the same bytes, except where both hold a memory address (Blender writes them, and they move now
and then even when nothing changed; most saves are identical to the byte). Where undo or a
rolled-back attribute write frees and reallocates data, Blender also leaves empty containers
behind, so the data-blocks are compared instead: every ID's settings, every mesh attribute's
values (topology included), the active and render colour attributes, custom properties, every
image's pixels.
"""
import hashlib
import json
import math
import re
import struct

import bpy
import numpy as np
import pytest

from bl_helpers import colors, configure, cornell, grid_mesh, lamp_over_floor, last_report, material

STAGES = ["export", "detector", "direct", "link", "solve", "refine", "gather"]


def save(path):
    bpy.ops.wm.save_as_mainfile(filepath=str(path), copy=True, compress=False)
    return path.read_bytes()


def _blocks(data: bytes):
    """(code, sdna, count, old address, body) of every block of a .blend file."""
    big = data[7:9] == b"17"  # Blender 5.0 header BLENDER17-01v0500: 32-byte block headers
    i, out = (17 if big else 12), []
    while i < len(data):
        code = data[i:i + 4]
        if big:
            sdna, = struct.unpack_from("<i", data, i + 4)
            old, length, nr = struct.unpack_from("<QqQ", data, i + 8)
            hs = 32
        else:
            length, old, sdna, nr = struct.unpack_from("<iQii", data, i + 4)
            hs = 24
        out.append((code, sdna, nr, old, data[i + hs:i + hs + length]))
        if code == b"ENDB":
            break
        i += hs + length
    return out


def _pointer_like(words, blocks):
    """Which 8-byte words look like an address of this file's memory (high 28 bits of a block's address)."""
    tops = {old >> 36 for _, _, _, old, _ in blocks if old}
    # or any user-space heap/mmap address on x86-64 Linux (0x5500_0000_0000 ... 0x7fff_ffff_ffff):
    # Blender 4.2 writes runtime pointers to memory no block of the file came from (a library's);
    # as data those 8 bytes would be a pair of denormal floats or an absurd integer
    heap = (words >= np.uint64(0x5500_0000_0000)) & (words < np.uint64(0x8000_0000_0000))
    return (np.isin(words >> np.uint64(36), np.array(sorted(tops), dtype=np.uint64)) | heap) & (words != 0)


def same_blend(a: bytes, b: bytes):
    """None if the two files hold the same data, else where they first differ.

    Byte-identical files are the same. Otherwise block by block: same codes, struct types,
    counts and sizes, and every 8-byte word equal except where both files hold an address
    (Blender writes memory addresses, which move when anything is reallocated)."""
    if a == b:
        return None
    ba, bb = _blocks(a), _blocks(b)
    if len(ba) != len(bb):
        return f"{len(ba)} blocks before, {len(bb)} after"
    for k, (x, y) in enumerate(zip(ba, bb)):
        if x[:3] != y[:3] or len(x[4]) != len(y[4]):
            return f"block {k}: {x[:3]} {len(x[4])} bytes before, {y[:3]} {len(y[4])} after"
        if x[4] == y[4] or x[0] == b"WM\x00\x00":
            # the window manager is the session's UI state, not scene data: Blender 4.2 writes a
            # word of it that differs between two saves of an unchanged file
            continue
        n = len(x[4]) // 8
        wa, wb = np.frombuffer(x[4][:n * 8], "<u8"), np.frombuffer(y[4][:n * 8], "<u8")
        bad = (wa != wb) & ~(_pointer_like(wa, ba) & _pointer_like(wb, bb))
        if bad.any() or x[4][n * 8:] != y[4][n * 8:]:
            w = int(np.flatnonzero(bad)[0]) if bad.any() else n
            return f"block {k} ({x[0]!r}, struct {x[1]}): word {w} differs"
    return None


LAYOUT = {"FLOAT_COLOR": ("color", 4, np.float32), "BYTE_COLOR": ("color", 4, np.float32),
          "FLOAT": ("value", 1, np.float32), "INT": ("value", 1, np.int32), "INT8": ("value", 1, np.int32),
          "BOOLEAN": ("value", 1, bool), "FLOAT_VECTOR": ("vector", 3, np.float32),
          "FLOAT2": ("vector", 2, np.float32), "INT32_2D": ("value", 2, np.int32)}


def datablocks():
    """A digest of every data-block a bake could touch, independent of where it sits in memory."""
    out = {}

    def rna(struct, depth=0):
        vals = {}
        for p in struct.bl_rna.properties:
            k = p.identifier
            if k in ("rna_type", "session_uid", "is_evaluated", "original", "users", "tag", "is_runtime_data"):
                continue
            try:
                v = getattr(struct, k)
            except Exception:
                continue
            if p.type == "POINTER":
                if isinstance(v, bpy.types.ID):
                    vals[k] = v.name_full
                elif v is not None and depth < 1:
                    vals[k] = rna(v, depth + 1)
            elif p.type == "COLLECTION":
                vals[k] = len(v)
            elif hasattr(v, "__len__") and not isinstance(v, str):
                vals[k] = [round(x, 6) if isinstance(x, float) else x for x in v]
            else:
                vals[k] = round(v, 6) if isinstance(v, float) and math.isfinite(v) else v
        return vals

    for coll in ("objects", "meshes", "materials", "images", "scenes", "collections", "worlds", "cameras",
                 "lights", "node_groups"):
        for idb in getattr(bpy.data, coll):
            d = {"rna": rna(idb), "props": {k: str(idb[k]) for k in idb.keys()}}
            if coll == "meshes":
                attrs = {}
                for a in idb.attributes:  # topology (".edge_verts", ...) included
                    prop, width, dtype = LAYOUT.get(a.data_type, (None, 0, None))
                    digest = len(a.data)
                    if prop is not None:
                        buf = np.empty(len(a.data) * width, dtype=dtype)
                        a.data.foreach_get(prop, buf)
                        digest = hashlib.sha1(buf.tobytes()).hexdigest()
                    attrs[a.name] = (a.data_type, a.domain, digest)
                ca = idb.color_attributes
                d["attributes"] = (attrs, ca.active_color_name,
                                   ca[ca.render_color_index].name if 0 <= ca.render_color_index < len(ca) else None)
            if coll == "images":
                px = np.empty(len(idb.pixels), dtype=np.float32)
                idb.pixels.foreach_get(px)
                d["pixels"] = hashlib.sha1(px.tobytes()).hexdigest()
            out[f"{coll}/{idb.name_full}"] = d
    # reprs of ID property groups carry a memory address (Blender 4.2): not data
    return re.sub(r"0x[0-9a-f]+", "0x", json.dumps(out, sort_keys=True, default=str))


class StageToken:
    """Cancels the solver the first time it checks the token while in ``stage``.

    Solver stages are the `stage` of its events; "solve" is inside the conjugate-gradient loop.
    """

    def __init__(self, stage):
        self.stage, self.hit, self.seen = stage, False, []

    def on_event(self, ev):
        self.seen.append(ev.stage)
        if ev.stage == self.stage:
            self.hit = True

    def cancel(self):
        self.hit = True

    @property
    def cancelled(self):
        if self.stage == "solve" and not self.hit:
            import sys
            f = sys._getframe(1)
            while f is not None and not self.hit:
                self.hit = f.f_code.co_name == "_cg"
                f = f.f_back
        return self.hit


def test_file_comparison_sees_the_same_data_and_a_changed_value(fresh, tmp_path):
    """The control for the comparisons below: an unchanged scene saves the same (mostly the very
    same bytes), and moving one vertex by 1e-6 m is seen."""
    objs = cornell()
    a = save(tmp_path / "a.blend")
    assert same_blend(a, save(tmp_path / "b.blend")) is None
    objs["floor"].data.vertices[0].co.x += 1e-6
    assert same_blend(a, save(tmp_path / "c.blend")) is not None


@pytest.mark.parametrize("stage", STAGES)
def test_cancel_at_every_stage_leaves_the_file_byte_for_byte(fresh, mod, tmp_path, stage):
    job = mod("operators.job")
    cornell()
    props = configure(use_importance=True)  # with the Cornell camera: the detector stage runs
    before = save(tmp_path / "before.blend")
    j = job.prepare(bpy.context, props)
    token = StageToken(stage)
    j._token = token
    j.run(on_event=token.on_event)
    assert j.cancelled and j.result is None, f"not cancelled at {stage}; stages seen {sorted(set(token.seen))}"
    with pytest.raises(job.BakeError, match="cancelled"):
        job.finish(bpy.context, props, j)
    assert same_blend(before, save(tmp_path / "after.blend")) is None


class DiskFull(OSError):
    pass


def _fail_on_second(monkeypatch, module, name):
    """Make module.name do its work, then fail on its second call (a write that dies half-way)."""
    real = getattr(module, name)
    calls = []

    def flaky(*args, **kw):
        out = real(*args, **kw)
        calls.append(args)
        if len(calls) == 2:
            raise DiskFull(28, "No space left on device")
        return out

    monkeypatch.setattr(module, name, flaky)
    return calls


def _bake_through_the_job(mod, error):
    """prepare / run / finish as the operator does, minus the operator (whose error report Blender
    keeps in the window manager, which is saved too): finish must fail with ``error``."""
    job = mod("operators.job")
    props = bpy.context.scene.radiosity
    j = job.prepare(bpy.context, props)
    j.run()
    with pytest.raises(job.BakeError, match=error):
        job.finish(bpy.context, props, j)


def test_write_failure_leaves_no_report_file(fresh, mod, monkeypatch, tmp_path):
    """The run report is written before the meshes: a failed write takes it back too (a report of
    an earlier bake that was already there is left as it was)."""
    lamp_over_floor()
    configure(selection="ALL", report_path=str(tmp_path / "new.json"))
    _fail_on_second(monkeypatch, mod("operators.writers"), "write_color_attribute")
    _bake_through_the_job(mod, "writing the bake failed")
    assert not (tmp_path / "new.json").exists()
    old = tmp_path / "old.json"
    old.write_text('{"earlier": true}')
    configure(selection="ALL", report_path=str(old))
    _fail_on_second(monkeypatch, mod("operators.writers"), "write_color_attribute")  # counts afresh
    _bake_through_the_job(mod, "writing the bake failed")
    assert old.read_text() == '{"earlier": true}'


def test_write_failure_leaves_no_half_written_attribute(fresh, mod, monkeypatch):
    """The second of two meshes fails after its attribute was made: the first one's is removed too.

    Compared data-block for data-block, not byte for byte: undoing an attribute frees and
    reallocates mesh arrays, and a .blend records the memory addresses of what it holds."""
    floor, lamp = lamp_over_floor()
    configure(selection="ALL")
    before = datablocks()
    calls = _fail_on_second(monkeypatch, mod("operators.writers"), "write_color_attribute")
    _bake_through_the_job(mod, "writing the bake failed .*No space left on device.*as it was")
    assert len(calls) == 2
    assert "Radiosity" not in floor.data.color_attributes and "Radiosity" not in lamp.data.color_attributes
    assert datablocks() == before


def test_failed_rebake_restores_the_previous_bake(fresh, mod, monkeypatch):
    """A re-bake whose second write fails puts the first bake's values back on both meshes."""
    floor, lamp = lamp_over_floor()
    configure(selection="ALL")
    assert bpy.ops.radiosity.bake() == {"FINISHED"}
    values = colors(floor).copy()
    bpy.data.materials["glow"].node_tree.nodes["Principled BSDF"].inputs["Emission Strength"].default_value = 9.0
    first = datablocks()  # the material edit is the user's; only the bake's writes may be undone
    _fail_on_second(monkeypatch, mod("operators.writers"), "write_color_attribute")
    with pytest.raises(RuntimeError, match="writing the bake failed"):
        bpy.ops.radiosity.bake()
    np.testing.assert_array_equal(colors(floor), values)
    assert datablocks() == first


def test_failed_write_removes_other_data_it_added(fresh, mod, monkeypatch):
    """A write that adds more than its attribute (another attribute, a UV map for an unwrap) and then
    fails: all of it goes."""
    floor, lamp = lamp_over_floor()
    configure(selection="ALL")
    before = datablocks()
    writers = mod("operators.writers")
    real = writers.write_color_attribute

    def adds_then_fails(mesh, *args, **kw):
        real(mesh, *args, **kw)
        mesh.uv_layers.new(name="BakeUnwrap")
        mesh.attributes.new("bake_scratch", "FLOAT", "POINT")
        if mesh == lamp.data:
            raise DiskFull(28, "No space left on device")

    monkeypatch.setattr(writers, "write_color_attribute", adds_then_fails)
    _bake_through_the_job(mod, "writing the bake failed")
    for me in (floor.data, lamp.data):
        assert "BakeUnwrap" not in me.uv_layers and "bake_scratch" not in me.attributes
    assert datablocks() == before


def _two_textured_meshes():
    floor, lamp = lamp_over_floor(uv=True)
    layer = lamp.data.uv_layers.new(name="UVMap")
    corner = np.array([lamp.data.vertices[l.vertex_index].co[:2] for l in lamp.data.loops]) / 0.5 + 0.5
    layer.data.foreach_set("uv", corner.astype(np.float32).ravel())
    configure(selection="ALL", target="TEXTURE", texture_size=16)
    return floor, lamp


def test_image_write_failure_leaves_no_image(fresh, mod, monkeypatch, tmp_path):
    """Texture target, two meshes: the second image fails once it exists (disk full while packing
    its EXR, simulated): neither image is left in the file."""
    _two_textured_meshes()
    file_before = save(tmp_path / "before.blend")
    calls = _fail_on_second(monkeypatch, mod("operators.writers"), "write_image")
    _bake_through_the_job(mod, "writing the bake failed")
    assert len(calls) == 2
    assert not [i.name for i in bpy.data.images if i.name.endswith("_Radiosity")]
    assert same_blend(file_before, save(tmp_path / "after.blend")) is None


def test_failed_texture_rebake_restores_the_previous_images(fresh, mod, monkeypatch):
    """A texture re-bake whose second image fails: both images get their previous pixels back."""
    floor, lamp = _two_textured_meshes()
    assert bpy.ops.radiosity.bake() == {"FINISHED"}
    bpy.data.materials["glow"].node_tree.nodes["Principled BSDF"].inputs["Emission Strength"].default_value = 9.0
    first = datablocks()  # the material edit is the user's; only the bake's writes may be undone
    calls = _fail_on_second(monkeypatch, mod("operators.writers"), "write_image")
    _bake_through_the_job(mod, "writing the bake failed")
    assert len(calls) == 2
    assert datablocks() == first


@pytest.mark.parametrize("failing", ["save_image", "set_preview"])
def test_failed_texture_bake_leaves_no_unwrap_file_or_preview(fresh, mod, monkeypatch, tmp_path, failing):
    """Texture target with a UV unwrap made for the bake, EXR files saved to a folder and the
    preview material: disk full while saving the second EXR (or a failure right after the preview
    switched the material slots) leaves no UV map, image, file or switched slot behind."""
    floor, lamp = lamp_over_floor()  # no UV maps: the bake unwraps them (RadiosityUV)
    folder = tmp_path / "maps"
    configure(selection="ALL", target="TEXTURE", texture_size=16, texture_unwrap="SMART",
              texture_output="EXR_HALF", texture_folder=str(folder), use_preview_material=True)
    before = datablocks()
    if failing == "save_image":
        calls = _fail_on_second(monkeypatch, mod("operators.writers"), "save_image")
    else:
        texture = mod("operators.texture")
        real, calls = texture.set_preview, []

        def switched_then_fails(*args, **kw):
            real(*args, **kw)
            calls.append(args)
            raise DiskFull(28, "No space left on device")

        monkeypatch.setattr(texture, "set_preview", switched_then_fails)
    _bake_through_the_job(mod, "writing the bake failed")
    assert calls, f"{failing} was not reached"
    for me in (floor.data, lamp.data):
        assert not me.uv_layers, [u.name for u in me.uv_layers]
    assert not folder.exists() or not list(folder.iterdir())
    assert datablocks() == before


def test_texture_rebake_at_another_size_keeps_the_image_and_its_users(fresh, mod, monkeypatch):
    """A material uses the baked image; a re-bake at another size resizes that image in place (the
    material keeps it), and a failed one puts the old size and pixels back."""
    floor, lamp = _two_textured_meshes()
    assert bpy.ops.radiosity.bake() == {"FINISHED"}
    img = bpy.data.images["floor_Radiosity"]
    node = floor.data.materials[0].node_tree.nodes.new("ShaderNodeTexImage")
    node.image = img
    configure(selection="ALL", target="TEXTURE", texture_size=32)
    assert bpy.ops.radiosity.bake() == {"FINISHED"}
    assert node.image == img and tuple(img.size) == (32, 32)
    configure(selection="ALL", target="TEXTURE", texture_size=8)
    before = datablocks()
    _fail_on_second(monkeypatch, mod("operators.writers"), "write_image")
    _bake_through_the_job(mod, "writing the bake failed")
    assert node.image == img and tuple(img.size) == (32, 32)
    assert datablocks() == before


def test_failed_refined_output_leaves_no_object_and_unhides_nothing(fresh, mod, monkeypatch):
    """Refined-mesh output hiding the originals: the second refined mesh fails after its attribute
    was written: no refined object, mesh or collection is left, and the originals are as they were."""
    lamp_over_floor()
    configure(selection="ALL", output_mesh="REFINED", hide_original=True, face_budget=2000)
    before = datablocks()
    calls = _fail_on_second(monkeypatch, mod("operators.writers"), "write_color_attribute")
    _bake_through_the_job(mod, "writing the bake failed")
    assert len(calls) == 2
    assert not [o.name for o in bpy.data.objects if o.name.endswith("_radiosity")]
    assert datablocks() == before


def test_undo_after_a_bake_restores_every_data_block(fresh):
    cornell()
    configure()
    bpy.ops.ed.undo_push(message="scene built")
    bpy.ops.ed.undo_push(message="before bake")
    before = datablocks()
    assert bpy.ops.radiosity.bake() == {"FINISHED"}
    assert datablocks() != before
    bpy.ops.ed.undo()
    assert datablocks() == before


def test_rebake_after_reload_is_bit_identical(fresh, tmp_path):
    """Deterministic seeds: the same file baked in two sessions (importance on, so the camera's
    rays too) writes the same bits."""
    cornell()
    configure(use_importance=True)
    path = tmp_path / "scene.blend"
    save(path)
    assert bpy.ops.radiosity.bake() == {"FINISHED"}
    first = {o.name: colors(o).copy() for o in bpy.data.objects if o.type == "MESH"}
    bpy.ops.wm.open_mainfile(filepath=str(path))
    assert bpy.ops.radiosity.bake() == {"FINISHED"}
    for name, c in first.items():
        np.testing.assert_array_equal(colors(bpy.data.objects[name]), c, err_msg=name)


def test_extreme_lamp_strengths_are_written_without_loss(fresh):
    """Lamps of strength 1e-6 and 1e6 write the values of strength 1 scaled by 1e-6 and 1e6, to
    float32 rounding (rtol 1e-6; the attribute is FLOAT_COLOR): no clamp, banding or lost range
    between the solver and the attribute."""
    floor, lamp = lamp_over_floor()
    configure(selection="ALL")
    strength = bpy.data.materials["glow"].node_tree.nodes["Principled BSDF"].inputs["Emission Strength"]
    baked = {}
    for k in (1.0, 1e-6, 1e6):
        strength.default_value = 5.0 * k
        assert bpy.ops.radiosity.bake() == {"FINISHED"}
        baked[k] = colors(floor)[:, :3].astype(np.float64)
    assert baked[1.0].min() > 0
    for k in (1e-6, 1e6):
        np.testing.assert_allclose(baked[k], baked[1.0] * k, rtol=1e-6)


# -- bad input -----------------------------------------------------------------------------------

def test_nan_vertices_are_left_out_with_a_warning_naming_the_object(fresh):
    floor, lamp = lamp_over_floor()
    broken = grid_mesh("broken", n=1, size=0.5, z=0.5, mat=material("grey2"))
    broken.data.vertices[0].co = (float("nan"), 0.0, float("inf"))
    bpy.context.view_layer.update()
    configure(selection="ALL")
    assert bpy.ops.radiosity.bake() == {"FINISHED"}
    warnings = last_report()["warnings"]
    assert any("'broken'" in w and "NaN/inf" in w for w in warnings), warnings
    for ob in (floor, lamp, broken):
        c = colors(ob)
        assert np.isfinite(c).all() and (c[:, :3] >= 0).all(), ob.name
    assert colors(floor)[:, :3].max() > 0


def test_negative_emission_and_albedo_above_one_warn_naming_the_material(fresh):
    floor, lamp = lamp_over_floor()
    grid_mesh("bad", n=1, size=0.5, z=0.5, mat=material("weird", base=(1.5, 0.5, 0.5), emission=(1, 1, 1),
                                                       strength=-4.0))
    bpy.context.view_layer.update()
    configure(selection="ALL")
    assert bpy.ops.radiosity.bake() == {"FINISHED"}
    warnings = " | ".join(last_report()["warnings"])
    assert "material 'weird'" in warnings and "negative emission" in warnings, warnings
    assert "albedo of 1 or more (1.5)" in warnings, warnings
    for ob in bpy.data.objects:
        c = colors(ob)
        assert np.isfinite(c).all() and (c[:, :3] >= 0).all(), ob.name


def test_unknown_shader_is_grey_with_a_warning_naming_the_material(fresh):
    floor, lamp = lamp_over_floor()
    glass = bpy.data.materials.new("glassy")
    glass.use_nodes = True
    nt = glass.node_tree
    nt.nodes.remove(nt.nodes["Principled BSDF"])
    node = nt.nodes.new("ShaderNodeBsdfGlass")
    nt.links.new(node.outputs[0], nt.nodes["Material Output"].inputs["Surface"])
    floor.data.materials[0] = glass
    configure()
    assert bpy.ops.radiosity.bake() == {"FINISHED"}
    assert any("'glassy'" in w and "grey" in w for w in last_report()["warnings"])
    assert np.isfinite(colors(floor)).all()


def test_linked_library_mesh_is_a_clear_error_and_nothing_is_written(fresh, mod, tmp_path):
    lib = tmp_path / "lib.blend"
    shelf = grid_mesh("shelf", n=1, size=1.0, z=0.3, mat=material("wood"), link=False)
    bpy.data.libraries.write(str(lib), {shelf}, fake_user=True)
    mesh = shelf.data
    bpy.data.objects.remove(shelf)
    bpy.data.meshes.remove(mesh)
    bpy.data.materials.remove(bpy.data.materials["wood"])
    with bpy.data.libraries.load(str(lib), link=True) as (src, dst):
        dst.objects = ["shelf"]
    bpy.context.scene.collection.objects.link(dst.objects[0])
    lamp_over_floor()
    props = configure(selection="ALL")
    # the error names the library, so the bake's Python touches it, and Blender 4.2 saves the
    # address of an ID's Python wrapper (ID.py_instance) once one exists: make it exist before
    assert all(lib.filepath for lib in bpy.data.libraries)
    before = save(tmp_path / "before.blend")
    job = mod("operators.job")
    with pytest.raises(job.BakeError, match="'shelf'.*linked from library"):
        job.prepare(bpy.context, props)
    assert same_blend(before, save(tmp_path / "after.blend")) is None
    with pytest.raises(RuntimeError, match="'shelf'.*linked from library"):  # what the user sees
        bpy.ops.radiosity.bake()


@pytest.mark.parametrize("argv, what", [(["--error", "-1"], "--error"), (["--error", "0"], "--error"),
                                        (["--max-elements", "-1"], "--max-elements"),
                                        (["--texture-size", "0"], "--texture-size"),
                                        (["--time-limit", "-5"], "--time-limit"),
                                        (["--error", "nan"], "--error")])
def test_cli_invalid_settings_fail_before_any_work(fresh, mod, tmp_path, capsys, argv, what):
    lamp_over_floor()
    before = save(tmp_path / "before.blend")
    assert mod("operators.cli").handler(argv) == 1
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and what in err, err
    assert same_blend(before, save(tmp_path / "after.blend")) is None


def test_python_api_rejects_an_unknown_target_and_clamps_numbers(fresh):
    """Through bpy the settings are typed properties: an unknown target is a TypeError, and numbers
    are held to their ranges by Blender itself (a negative error becomes the smallest allowed)."""
    s = bpy.context.scene.radiosity
    with pytest.raises(TypeError):
        s.target = "POINT_CLOUD"
    s.error_threshold = -1.0
    s.max_elements = -5
    assert s.error_threshold > 0 and s.max_elements == 0
