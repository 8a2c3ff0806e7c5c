"""Blender adapters: export (depsgraph -> solver.Scene), detectors, the bake operator, the CLI, writers.

Only ``bake`` and ``cli`` load when the add-on is enabled; the rest (numpy, the solver)
loads on the first bake.
"""
import bpy

from . import bake, cli

_cli_handle = None


def register():
    global _cli_handle
    for cls in bake.classes:
        bpy.utils.register_class(cls)
    if hasattr(bpy.utils, "register_cli_command"):
        _cli_handle = bpy.utils.register_cli_command("radiosity_bake", cli.handler)


def unregister():
    global _cli_handle
    if _cli_handle is not None:
        bpy.utils.unregister_cli_command(_cli_handle)
        _cli_handle = None
    for cls in reversed(bake.classes):
        bpy.utils.unregister_class(cls)
