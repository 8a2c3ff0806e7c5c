"""The preview material: shows the baked attribute as emission, without touching anyone's materials.

It is set as the view layer's material override (Cycles and EEVEE then render every object
with it), so turning the preview off restores the scene's own look exactly.
"""
import warnings

import bpy

MATERIAL_NAME = "Radiosity Preview"
OWNER_KEY = "radiosity_bake_preview"


def preview_material(attribute_name: str):
    mat = bpy.data.materials.get(MATERIAL_NAME)
    if mat is None or not mat.get(OWNER_KEY):
        mat = bpy.data.materials.new(MATERIAL_NAME)
        mat[OWNER_KEY] = True
    with warnings.catch_warnings():  # deprecated (always on) in Blender 5.0, needed before
        warnings.simplefilter("ignore", DeprecationWarning)
        mat.use_nodes = True
    nt = mat.node_tree
    nt.nodes.clear()
    attr = nt.nodes.new("ShaderNodeAttribute")
    attr.attribute_type = "GEOMETRY"
    attr.attribute_name = attribute_name
    attr.location = (-400, 0)
    emit = nt.nodes.new("ShaderNodeEmission")
    emit.inputs["Strength"].default_value = 1.0
    out = nt.nodes.new("ShaderNodeOutputMaterial")
    out.location = (250, 0)
    nt.links.new(attr.outputs["Color"], emit.inputs["Color"])
    nt.links.new(emit.outputs["Emission"], out.inputs["Surface"])
    return mat


def set_preview(view_layer, on: bool, attribute_name: str):
    current = view_layer.material_override
    if on:
        view_layer.material_override = preview_material(attribute_name)
    elif current is not None and current.get(OWNER_KEY):
        view_layer.material_override = None
