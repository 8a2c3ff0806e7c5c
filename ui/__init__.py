"""Blender UI: the settings PropertyGroup at ``scene.radiosity`` and the Render-properties panel."""
from . import panel, properties


def register():
    properties.register()
    panel.register()


def unregister():
    panel.unregister()
    properties.unregister()
