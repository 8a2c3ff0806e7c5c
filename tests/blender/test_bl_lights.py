"""Each Blender light type and the world colour, through the add-on, against Cycles.

The references (tests/data/lights/*.npz, made by tests/references/make_light_references.py
at 4096 spp) are Cycles bakes of a 20 x 20-quad plane (Diffuse BSDF, albedo 0.8) lit by one
light. We rebuild the same scene with that script's own builders, bake it with
bpy.ops.radiosity.bake(), and require <= 2 % relative RMS (RMS of the difference over RMS of
the reference, all vertices and channels) for both quantities — the issue's tolerance;
the 4096-spp references carry well under 1 % noise of their own.
"""
import glob
import json
import os

import bpy
import numpy as np
import pytest

from bl_helpers import colors, configure

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
CASES = sorted(glob.glob(os.path.join(ROOT, "tests", "data", "lights", "*.npz")))
TOLERANCE = 0.02


def rel_rms(ours, ref):
    return float(np.sqrt(np.mean((ours - ref) ** 2)) / np.sqrt(np.mean(ref ** 2)))


@pytest.mark.parametrize("path", CASES, ids=[os.path.basename(p)[:-4] for p in CASES])
def test_light_agrees_with_cycles(fresh, path):
    import addon_utils
    from tests.references import make_light_references as ref

    data = np.load(path)
    k = json.loads(str(data["params"]))
    ref.reset_scene(16, 0)  # factory reset + black world; Cycles settings are irrelevant here
    addon_utils.enable("bl_ext.user_default.radiosity_bake", default_set=True)
    verts, faces = ref.plane_grid(k.get("plane_quads", [20])[0], k.get("plane_size", 4.0))
    plane = ref.mesh_object("Plane", verts, faces, ref.diffuse_material("White", k["albedo"]))
    ref.add_light(k)
    bpy.context.view_layer.update()
    for o in bpy.context.view_layer.objects:
        o.select_set(o == plane)
    np.testing.assert_allclose(np.array([v.co for v in plane.data.vertices]), data["positions"], atol=1e-5)
    errors = {}
    for quantity in ("LIGHTING", "COMBINED"):
        configure(quantity=quantity, attribute_name=quantity, use_importance=False, error_threshold=0.06)
        assert bpy.ops.radiosity.bake() == {"FINISHED"}
        errors[quantity] = rel_rms(colors(plane, quantity)[:, :3], data[quantity.lower()])
    print(f"{k['name']}: relative RMS lighting {errors['LIGHTING']:.4f}, combined {errors['COMBINED']:.4f}")
    assert max(errors.values()) <= TOLERANCE, errors
