"""Bake settings, stored per scene at ``scene.radiosity``."""
import bpy
from bpy.props import (BoolProperty, EnumProperty, FloatProperty, IntProperty, PointerProperty,
                       StringProperty)


def _preview_changed(self, context):
    from ..operators import preview
    preview.set_preview(context.view_layer, self.use_preview_material, self.attribute_name)


class RadiositySettings(bpy.types.PropertyGroup):
    target: EnumProperty(
        name="Target",
        items=[("VERTEX_COLORS", "Color Attribute", "Write a FLOAT_COLOR attribute on each baked mesh"),
               ("TEXTURE", "Texture", "Write a float image per baked mesh through its UV map "
                "(named <object>_<attribute>, packed into the .blend)")],
        default="VERTEX_COLORS")
    output_mesh: EnumProperty(
        name="Output Mesh",
        items=[("ORIGINAL", "Original", "Write onto the baked meshes themselves"),
               ("REFINED", "Refined", "Make a new object <name>_radiosity per baked mesh (collection "
                "'Radiosity Bake') whose faces are the solved elements, with the baked colours, the "
                "original materials, interpolated UVs and the original transform; the original is untouched")],
        default="ORIGINAL")
    face_budget: IntProperty(name="Face Budget", default=100_000, min=1,
                             description="Most faces of all refined meshes together; the report says if "
                                         "it was reached")
    use_inspection: BoolProperty(
        name="Inspection Attributes", default=False,
        description="Write face attributes 'Radiosity Importance' (normalised), 'Radiosity Level' "
                    "(subdivision depth) and 'Radiosity Error' (estimated error) on the refined meshes")
    hide_original: BoolProperty(name="Hide Originals in Render", default=False,
                                description="Hide the baked originals in renders once their refined "
                                            "meshes exist (they still take part in later bakes)")
    quantity: EnumProperty(
        name="Quantity",
        items=[("COMBINED", "Combined",
                "Outgoing radiance including emission, as Cycles' Combined bake of a diffuse scene"),
               ("LIGHTING", "Lighting",
                "Irradiance / pi, as Cycles' Diffuse bake with Direct + Indirect and no Color")],
        default="COMBINED")
    selection: EnumProperty(
        name="Bake",
        items=[("SELECTED", "Selected", "Bake the selected meshes (all visible meshes when none is selected)"),
               ("ALL", "All", "Bake every render-visible mesh")],
        default="SELECTED")
    use_importance: BoolProperty(
        name="Importance", default=True,
        description="Refine where the camera looks (Smits' importance); off: view-independent bake")
    camera_source: EnumProperty(
        name="Views",
        items=[("SCENE", "Scene Camera", "The scene's active camera"),
               ("COLLECTION", "Collection", "Every camera in a collection, merged into one importance")],
        default="SCENE")
    camera_collection: PointerProperty(name="Cameras", type=bpy.types.Collection,
                                       description="Collection whose cameras are the views")
    use_camera_frames: BoolProperty(name="Animation Frames", default=False,
                                    description="Use the cameras at several frames of the animation")
    camera_frame_start: IntProperty(name="Start", default=1)
    camera_frame_end: IntProperty(name="End", default=250)
    camera_frame_step: IntProperty(name="Step", default=25, min=1)
    error_threshold: FloatProperty(
        name="Error", default=0.01, min=1e-6, max=1.0, precision=4,
        description="Target relative error of the (importance-weighted) solution")
    max_elements: IntProperty(name="Max Elements", default=500_000, min=1,
                              description="Element budget; refinement stops there")
    time_limit: FloatProperty(name="Time Limit", default=0.0, min=0.0, unit="TIME_ABSOLUTE",
                              description="Seconds for refinement, 0 = no limit")
    attribute_name: StringProperty(name="Attribute", default="Radiosity",
                                   description="Name of the colour attribute written")
    domain: EnumProperty(
        name="Domain",
        items=[("POINT", "Vertex", "One colour per vertex: the mean of its face corners (as Cycles)"),
               ("CORNER", "Face Corner", "One colour per face corner")],
        default="POINT")
    texture_size: IntProperty(name="Size", default=256, min=8, max=8192, subtype="PIXEL",
                              description="Width and height of the baked images")
    texture_margin: IntProperty(name="Margin", default=4, min=0, max=64, subtype="PIXEL",
                                description="Texels filled around the UV islands, against seams")
    uv_map: StringProperty(name="UV Map", default="",
                           description="UV map to bake through; empty: the mesh's render UV map")
    overwrite: BoolProperty(name="Overwrite", default=False,
                            description="Replace an attribute of the same name this add-on did not create")
    use_preview_material: BoolProperty(
        name="Preview Material", default=False, update=_preview_changed,
        description="Render every object with the baked attribute as emission (a view-layer material override; "
                    "off restores the scene's materials)")
    report_path: StringProperty(name="Report", default="", subtype="FILE_PATH",
                                description="Optional JSON file for the run report")
    last_report: StringProperty(name="Last Report", default="", options={"HIDDEN"},
                                description="JSON summary of the last bake (shown in the panel)")


def register():
    bpy.utils.register_class(RadiositySettings)
    bpy.types.Scene.radiosity = PointerProperty(type=RadiositySettings)


def unregister():
    del bpy.types.Scene.radiosity
    bpy.utils.unregister_class(RadiositySettings)
