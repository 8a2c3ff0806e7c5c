"""Bake settings, stored per scene at ``scene.radiosity``."""
import bpy
from bpy.props import (BoolProperty, EnumProperty, FloatProperty, IntProperty, PointerProperty,
                       StringProperty)


def _preview_changed(self, context):
    if self.target == "TEXTURE":
        from ..operators import texture
        texture.set_preview(context, texture.baked_images(context, self), self.use_preview_material)
        return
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
    gather_unseen: BoolProperty(
        name="Gather Unseen", default=False,
        description="With importance: also run the final gather where no camera looks (slower); off: "
                    "those points keep the solver's element values. Texture bakes always gather everywhere")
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
        description="Target relative error of the baked light where the cameras look (all of it without "
                    "importance): refinement stops when its estimate is below this. 0.01 = 1 %")
    max_elements: IntProperty(name="Max Elements", default=0, min=0,
                              description="Element budget; refinement stops there. 0 = a tenth of the memory "
                                          "available when the bake starts, which also caps larger numbers")
    max_links: IntProperty(name="Max Links", default=0, min=0,
                           description="Link budget (links take most of the memory); 0 = half the memory "
                                       "available when the bake starts, which also caps larger numbers")
    time_limit: FloatProperty(name="Time Limit", default=0.0, min=0.0, unit="TIME_ABSOLUTE",
                              description="Seconds for refinement, 0 = no limit")
    threads: IntProperty(name="Threads", default=0, min=0, max=1024,
                         description="Threads for ray casting and the solver's array work; 0 = all the "
                                     "machine's cores. The bake is the same for any number")
    attribute_name: StringProperty(name="Attribute", default="Radiosity",
                                   description="Name of the colour attribute written")
    domain: EnumProperty(
        name="Domain",
        items=[("POINT", "Vertex", "One colour per vertex: the mean of its face corners (as Cycles)"),
               ("CORNER", "Face Corner", "One colour per face corner")],
        default="POINT")
    texture_size_mode: EnumProperty(
        name="Size From",
        items=[("FIXED", "Size", "Every image Size x Size texels (an object's custom property "
                "radiosity_texture_size overrides it)"),
               ("DENSITY", "Texel Density", "Size from the object's surface area and its UV layout's coverage")],
        default="FIXED")
    texture_size: IntProperty(name="Size", default=256, min=8, max=8192, subtype="PIXEL",
                              description="Width and height of the baked images")
    texel_density: FloatProperty(name="Texels per Metre", default=256.0, min=1.0, max=65536.0,
                                 description="Texture size from the texel density: texels per metre of surface")
    texture_margin: IntProperty(name="Margin", default=16, min=0, max=64, subtype="PIXEL",
                                description="Texels filled around the UV islands, against dark seams "
                                            "under filtering and mip-mapping")
    texture_samples: IntProperty(name="Samples", default=3, min=1, max=8,
                                 description="Samples per texel along each axis (box filter over the texel)")
    texture_node_spacing: FloatProperty(name="Node Spacing", default=8.0, min=0.5, max=64.0,
                                        description="Texels between the first gathered points; they are "
                                                    "refined where the lighting bends or shadows cross")
    texture_tolerance: FloatProperty(name="Interpolation Tolerance", default=0.05, min=0.001, max=0.5,
                                     description="Relative deviation from linear between gathered points "
                                                 "that refines them")
    texture_unwrap: EnumProperty(
        name="Create UV Map",
        items=[("NONE", "None", "Objects without a UV map are an error"),
               ("SMART", "Smart UV Project", "Objects without one get a UV map RadiosityUV (Smart UV Project)"),
               ("LIGHTMAP", "Lightmap Pack", "Objects without one get a UV map RadiosityUV (Lightmap Pack)")],
        default="NONE")
    use_texture_atlas: BoolProperty(
        name="One Atlas", default=False,
        description="All baked objects into one image <attribute>_atlas (their UV layouts must not overlap)")
    texture_output: EnumProperty(
        name="Save",
        items=[("PACK", "Packed", "Keep the images in the .blend file"),
               ("EXR_HALF", "OpenEXR Half", "Also save <image>.exr (16-bit float) to the folder"),
               ("EXR_FULL", "OpenEXR Float", "Also save <image>.exr (32-bit float) to the folder"),
               ("PNG", "PNG", "Also save <image>.png (8-bit, the scene's view transform applied)")],
        default="PACK")
    texture_folder: StringProperty(name="Folder", default="//radiosity", subtype="DIR_PATH",
                                   description="Where saved images go")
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
