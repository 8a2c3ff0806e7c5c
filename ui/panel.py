"""Properties editor > Render > Radiosity Bake."""
import json

import bpy


class RENDER_PT_radiosity_bake(bpy.types.Panel):
    bl_label = "Radiosity Bake"
    bl_space_type = "PROPERTIES"
    bl_region_type = "WINDOW"
    bl_context = "render"
    bl_options = {"DEFAULT_CLOSED"}

    def draw(self, context):
        layout = self.layout
        layout.use_property_split = True
        layout.use_property_decorate = False
        s = context.scene.radiosity

        col = layout.column()
        col.prop(s, "target")
        col.prop(s, "quantity")
        col.prop(s, "selection")
        col.prop(s, "attribute_name")
        if s.target == "VERTEX_COLORS":
            col.prop(s, "domain")
            col.prop(s, "output_mesh")
            if s.output_mesh == "REFINED":
                col.prop(s, "face_budget")
                col.prop(s, "use_inspection")
                col.prop(s, "hide_original")
            col.prop(s, "use_preview_material")
        else:
            col.prop(s, "texture_size_mode")
            col.prop(s, "texture_size" if s.texture_size_mode == "FIXED" else "texel_density")
            col.prop(s, "texture_margin")
            col.prop(s, "texture_samples")
            col.prop(s, "uv_map")
            col.prop(s, "texture_unwrap")
            col.prop(s, "use_texture_atlas")
            col.prop(s, "texture_output")
            if s.texture_output != "PACK":
                col.prop(s, "texture_folder")
            col.prop(s, "use_preview_material")
        col.prop(s, "overwrite")

        col = layout.column(heading="Camera")
        col.prop(s, "use_importance")
        sub = col.column()
        sub.active = s.use_importance
        sub.prop(s, "gather_unseen")
        sub.prop(s, "camera_source")
        if s.camera_source == "COLLECTION":
            sub.prop(s, "camera_collection")
        sub.prop(s, "use_camera_frames")
        if s.use_camera_frames:
            row = sub.column(align=True)
            row.prop(s, "camera_frame_start")
            row.prop(s, "camera_frame_end")
            row.prop(s, "camera_frame_step")

        col = layout.column(heading="Quality")
        col.prop(s, "error_threshold")
        col.prop(s, "max_elements")
        col.prop(s, "max_links")
        col.prop(s, "time_limit")
        col.prop(s, "threads")
        col.prop(s, "report_path")

        layout.operator("radiosity.bake", icon="RENDER_STILL")

        if s.last_report:
            draw_report(layout.box(), s.last_report)


def draw_report(box, text):
    try:
        r = json.loads(text)
    except ValueError:
        return
    box.label(text="Last bake", icon="INFO")
    col = box.column(align=True)

    def row(label, value):
        if value is not None:
            split = col.split(factor=0.45)
            split.label(text=label)
            split.label(text=str(value))

    row("Time", f"{r['seconds']:.2f} s" if r.get("seconds") is not None else None)
    row("Elements", _count(r.get("elements")))
    row("Links", _count(r.get("links")))
    row("Rays", _count(r.get("rays")))
    row("Estimated error", f"{r['error']:.3g}" if isinstance(r.get("error"), (int, float)) else None)
    resp = r.get("detector_response")
    if isinstance(resp, (list, tuple)) and len(resp) == 2:
        row("Detector response", f"{resp[0]:.4g} / {resp[1]:.4g}")
    row("Baked", f"{r.get('objects', 0)} objects, {_count(r.get('points'))} points")
    ref = r.get("refined")
    if isinstance(ref, dict):
        row("Refined", f"{_count(ref.get('faces'))} faces" + (" (budget reached)" if ref.get("budget_reached") else ""))
    for item in r.get("skipped", []) or []:
        col.label(text=f"Skipped: {item}", icon="FORWARD")
    for item in r.get("warnings", []) or []:
        col.label(text=item, icon="ERROR")


def _count(n):
    return None if n is None else f"{n:,}"


def register():
    bpy.utils.register_class(RENDER_PT_radiosity_bake)


def unregister():
    bpy.utils.unregister_class(RENDER_PT_radiosity_bake)
