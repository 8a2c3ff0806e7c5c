# SPDX-License-Identifier: GPL-3.0-or-later
"""Radiosity Bake: bake global illumination (hierarchical radiosity) into colour attributes.

Enabling the add-on registers only properties, the operator and the panel; the
solver (numpy, embreex) and the exporters load on the first bake, as in
glTF-Blender-IO.
"""


def register():
    from . import operators, ui
    ui.register()
    operators.register()


def unregister():
    from . import operators, ui
    operators.unregister()
    ui.unregister()
