"""bpy.ops.radiosity.bake() on small generated scenes: what it writes, and what it must not touch."""
import json

import bpy
import numpy as np
import pytest

from bl_helpers import QUICK, colors, configure, cornell, grid_mesh, lamp_over_floor, last_report, material, snapshot


def test_enabled_with_documented_defaults(fresh):
    s = bpy.context.scene.radiosity
    assert hasattr(bpy.types, "RADIOSITY_OT_bake")
    assert bpy.types.RADIOSITY_OT_bake.bl_options == {"REGISTER", "UNDO"}
    assert (s.target, s.quantity, s.use_importance, s.attribute_name, s.domain, s.selection) == \
        ("VERTEX_COLORS", "COMBINED", True, "Radiosity", "POINT", "SELECTED")
    assert s.error_threshold > 0 and s.max_elements == 0 and s.time_limit == 0.0 and s.report_path == ""
    assert hasattr(bpy.types, "RENDER_PT_radiosity_bake")


def test_bake_writes_active_float_color_attribute(fresh, tmp_path):
    objs = cornell()
    configure(report_path=str(tmp_path / "report.json"))
    assert bpy.ops.radiosity.bake() == {"FINISHED"}
    for name, ob in objs.items():
        if name == "camera":
            continue
        me = ob.data
        a = me.color_attributes["Radiosity"]
        assert (a.data_type, a.domain) == ("FLOAT_COLOR", "POINT")
        assert me.color_attributes.active_color_name == "Radiosity"
        assert me.color_attributes[me.color_attributes.render_color_index].name == "Radiosity"
        c = colors(ob)
        assert c.shape == (len(me.vertices), 4) and np.isfinite(c).all() and (c[:, :3] >= 0).all()
        assert np.all(c[:, 3] == 1.0)
        assert json.loads(me["radiosity_bake_attributes"]) == ["Radiosity"]
    # The light's COMBINED value is its emitted radiance; the floor is lit.
    from tests.scenes import cornell as cb
    np.testing.assert_allclose(colors(objs["light"])[:, :3].mean(0), cb.LIGHT_COLOR * cb.LIGHT_STRENGTH, rtol=0.02)
    assert colors(objs["floor"])[:, :3].mean() > 0.01
    rep = last_report()
    assert rep["objects"] == 8 and rep["elements"] > 0 and rep["links"] > 0 and rep["rays"] > 0
    full = json.loads((tmp_path / "report.json").read_text())
    assert full["summary"]["points"] == rep["points"] and "solver" in full


def test_lighting_quantity_and_corner_domain(fresh):
    floor, lamp = lamp_over_floor()
    configure(quantity="LIGHTING", domain="CORNER", attribute_name="Lit")
    assert bpy.ops.radiosity.bake() == {"FINISHED"}
    a = floor.data.color_attributes["Lit"]
    assert a.domain == "CORNER" and len(a.data) == len(floor.data.loops)
    lit = colors(floor, "Lit")[:, :3]
    # LIGHTING is irradiance / pi, independent of the floor's albedo 0.5; COMBINED would be half of it.
    configure(quantity="COMBINED", domain="CORNER", attribute_name="Comb")
    assert bpy.ops.radiosity.bake() == {"FINISHED"}
    comb = colors(floor, "Comb")[:, :3]
    np.testing.assert_allclose(comb, 0.5 * lit, rtol=0.05, atol=1e-4)
    assert sorted(json.loads(floor.data["radiosity_bake_attributes"])) == ["Comb", "Lit"]


def test_selection_bakes_only_selected_but_all_cast_light(fresh):
    floor, lamp = lamp_over_floor()
    for o in bpy.context.view_layer.objects:
        o.select_set(o == floor)
    configure()
    assert bpy.ops.radiosity.bake() == {"FINISHED"}
    assert "Radiosity" in floor.data.color_attributes
    assert "Radiosity" not in lamp.data.color_attributes
    assert colors(floor)[:, :3].max() > 0
    assert last_report()["objects"] == 1


def test_rebake_is_idempotent(fresh):
    objs = cornell()
    configure()
    assert bpy.ops.radiosity.bake() == {"FINISHED"}
    first = colors(objs["floor"]).copy()
    n_attr = len(objs["floor"].data.attributes)
    assert bpy.ops.radiosity.bake() == {"FINISHED"}
    assert len(objs["floor"].data.attributes) == n_attr
    assert [a.name for a in objs["floor"].data.color_attributes] == ["Radiosity"]
    np.testing.assert_array_equal(colors(objs["floor"]), first)


def test_undo_restores_the_scene(fresh):
    objs = cornell()
    configure()
    bpy.ops.ed.undo_push(message="scene built")  # the undo stack's first step cannot be undone to
    bpy.ops.ed.undo_push(message="before bake")
    before = snapshot()
    assert bpy.ops.radiosity.bake() == {"FINISHED"}
    assert snapshot() != before
    bpy.ops.ed.undo()
    assert snapshot() == before
    assert "Radiosity" not in bpy.data.objects["floor"].data.color_attributes


def test_no_emitter_is_a_one_line_error(fresh):
    grid_mesh("floor", mat=material("grey"))
    configure()
    before = snapshot()
    with pytest.raises(RuntimeError, match="nothing emits light"):
        bpy.ops.radiosity.bake()
    assert snapshot() == before


def test_no_camera_warns_and_bakes_view_independently(fresh):
    floor, lamp = lamp_over_floor()
    configure(use_importance=True)
    assert bpy.context.scene.camera is None
    assert bpy.ops.radiosity.bake() == {"FINISHED"}
    rep = last_report()
    assert rep["use_importance"] is False
    assert any("no camera" in w for w in rep["warnings"])
    assert "Radiosity" in floor.data.color_attributes


def test_foreign_attribute_is_left_alone_unless_overwrite(fresh):
    floor, lamp = lamp_over_floor()
    mine = floor.data.color_attributes.new("Radiosity", "BYTE_COLOR", "CORNER")
    mine.data.foreach_set("color", np.full(len(mine.data) * 4, 0.25, dtype=np.float32))
    configure()
    before = snapshot()
    with pytest.raises(RuntimeError, match="did not create"):
        bpy.ops.radiosity.bake()
    assert snapshot() == before
    configure(overwrite=True)
    assert bpy.ops.radiosity.bake() == {"FINISHED"}
    a = floor.data.color_attributes["Radiosity"]
    assert (a.data_type, a.domain) == ("FLOAT_COLOR", "POINT")


def test_texture_target_writes_a_packed_float_image(fresh):
    floor, lamp = lamp_over_floor(n=4, uv=True)
    for o in bpy.context.view_layer.objects:
        o.select_set(o == floor)
    configure(target="VERTEX_COLORS", quantity="LIGHTING", attribute_name="V")
    assert bpy.ops.radiosity.bake() == {"FINISHED"}
    configure(target="TEXTURE", quantity="LIGHTING", attribute_name="T", texture_size=32, texture_margin=2)
    assert bpy.ops.radiosity.bake() == {"FINISHED"}
    img = bpy.data.images["floor_T"]
    assert tuple(img.size) == (32, 32) and img.is_float and img.packed_file is not None
    px = np.empty(32 * 32 * 4, dtype=np.float32)
    img.pixels.foreach_get(px)
    px = px.reshape(32, 32, 4)
    assert np.all(px[..., 3] == 1)  # the UVs cover the whole square
    # Texel (x, y) sits at floor position ((x + 0.5) / 32 - 0.5) * 2: compare the texture at the
    # texels nearest the floor's vertices with the vertex bake (both irradiance / pi).
    vert = colors(floor, "V")[:, :3]
    co = np.array([v.co for v in floor.data.vertices])
    xy = np.clip(np.round((co[:, :2] / 2 + 0.5) * 32 - 0.5).astype(int), 0, 31)
    tex = px[xy[:, 1], xy[:, 0], :3]
    np.testing.assert_allclose(tex, vert, rtol=0.1)
    assert "T" not in floor.data.color_attributes


def test_texture_target_needs_a_uv_map(fresh):
    lamp_over_floor()
    configure(target="TEXTURE")
    before = snapshot()
    with pytest.raises(RuntimeError, match="has no UV map"):
        bpy.ops.radiosity.bake()
    assert snapshot() == before


def test_cancel_leaves_the_scene_unchanged(fresh, mod):
    """The modal path: a worker thread solves, the main thread cancels; nothing may be written."""
    job = mod("operators.job")
    cornell()
    props = configure()
    bpy.ops.ed.undo_push(message="before")
    before = snapshot()
    j = job.prepare(bpy.context, props)
    seen = []
    j.start()
    # Cancel as soon as the solver has reported anything (the worker thread is running).
    for _ in range(600):
        seen += j.poll()
        if seen:
            break
        j.wait(0.01)
    j.cancel()
    assert j.wait(10.0), "solver did not honour the cancel token within 10 s"
    assert j.cancelled and j.result is None
    with pytest.raises(job.BakeError, match="cancelled"):
        job.finish(bpy.context, props, j)
    assert snapshot() == before


def test_invoke_without_window_runs_synchronously(fresh):
    lamp_over_floor()
    configure()
    assert bpy.ops.radiosity.bake("INVOKE_DEFAULT") == {"FINISHED"}


def test_preview_material_is_a_reversible_override(fresh):
    floor, lamp = lamp_over_floor()
    configure(use_preview_material=True)
    assert bpy.ops.radiosity.bake() == {"FINISHED"}
    vl = bpy.context.view_layer
    mat = vl.material_override
    assert mat is not None and mat.name == "Radiosity Preview"
    attr = next(n for n in mat.node_tree.nodes if n.bl_idname == "ShaderNodeAttribute")
    assert attr.attribute_name == "Radiosity"
    assert floor.data.materials[0].name == "grey"  # the scene's own materials are untouched
    bpy.context.scene.radiosity.use_preview_material = False
    assert vl.material_override is None


class _Layout:
    """Stands in for UILayout (no window in background mode): records the properties drawn."""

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


def test_panel_draws_settings_and_last_bake_figures(fresh):
    lamp_over_floor()
    configure()
    assert bpy.ops.radiosity.bake() == {"FINISHED"}
    log = []
    panel = bpy.types.RENDER_PT_radiosity_bake

    class Self:
        layout = _Layout(log)

    panel.draw(Self(), bpy.context)
    for prop in ("target", "quantity", "use_importance", "gather_unseen", "error_threshold", "max_elements", "time_limit", "threads",
                 "attribute_name", "domain", "report_path"):
        assert prop in log
    for label in ("Time", "Elements", "Links", "Rays", "Estimated error", "Detector response"):
        assert label in log
    assert any(str(x).startswith("Skipped:") for x in log)


def _modal_driver(mod, log):
    """The operator's modal/finish methods on a stand-in instance (background mode runs no timers)."""
    real = mod("operators.bake").RADIOSITY_OT_bake

    class Driver:
        _timer = None
        modal = real.modal
        _finish = real._finish
        _cleanup = real._cleanup
        _status = real._status

        def report(self, kind, msg):
            log.append((next(iter(kind)), msg))

    return Driver()


class _Event:
    def __init__(self, type, value="NOTHING"):
        self.type, self.value = type, value


def test_modal_drains_events_then_writes(fresh, mod):
    job = mod("operators.job")
    floor, lamp = lamp_over_floor()
    props = configure()
    log = []
    d = _modal_driver(mod, log)
    d._job = job.prepare(bpy.context, props)
    d._job.info["_reported"] = []
    d._job.start()
    result = {"RUNNING_MODAL"}
    for _ in range(3000):
        result = d.modal(bpy.context, _Event("TIMER"))
        if result != {"RUNNING_MODAL"}:
            break
        d._job.wait(0.01)
    assert result == {"FINISHED"}
    assert "Radiosity" in floor.data.color_attributes
    assert any(k == "INFO" and "baked" in m for k, m in log)


def test_modal_escape_cancels_and_writes_nothing(fresh, mod):
    job = mod("operators.job")
    cornell()
    props = configure()
    bpy.ops.ed.undo_push(message="scene built")
    before = snapshot()
    log = []
    d = _modal_driver(mod, log)
    d._job = job.prepare(bpy.context, props)
    d._job.info["_reported"] = []
    d._job.start()
    assert d.modal(bpy.context, _Event("ESC", "PRESS")) == {"RUNNING_MODAL"}
    result = {"RUNNING_MODAL"}
    for _ in range(1000):
        result = d.modal(bpy.context, _Event("TIMER"))
        if result != {"RUNNING_MODAL"}:
            break
        d._job.wait(0.01)
    assert result == {"CANCELLED"}
    assert any("cancelled" in m for _, m in log)
    assert snapshot() == before


def test_texture_rebake_replaces_only_our_image(fresh):
    floor, lamp = lamp_over_floor(uv=True)
    for o in bpy.context.view_layer.objects:
        o.select_set(o == floor)
    foreign = bpy.data.images.new("floor_Radiosity", 4, 4)
    configure(target="TEXTURE", texture_size=16)
    with pytest.raises(RuntimeError, match="did not create"):
        bpy.ops.radiosity.bake()
    assert tuple(foreign.size) == (4, 4)
    configure(target="TEXTURE", texture_size=16, attribute_name="Baked")
    assert bpy.ops.radiosity.bake() == {"FINISHED"}
    assert bpy.ops.radiosity.bake() == {"FINISHED"}  # ours: replaced in place, no "Baked.001"
    assert [i.name for i in bpy.data.images if i.name.startswith("floor_Baked")] == ["floor_Baked"]
