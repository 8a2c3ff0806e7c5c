"""Agreement with Cycles on the Cornell box, through the installed add-on.

Reference: tests/data/cornell_combined_16k.npz (tests/references/make_cornell_reference.py:
Cycles COMBINED vertex-colour bake, 16384 spp, seed 7, adaptive sampling / denoising / clamps
off, 64 bounces; one row per vertex of every object). Metric: relative RMS = RMS of the
difference over RMS of the reference, over RGB of the vertices compared (``rel_l2`` in
docs/cycles-units.md, where the reference's own noise on it is measured at ~0.2 %). The
light's own vertices are left out of the sums: their COMBINED value is just the emitted
radiance (~15), which would dominate the norm and hide the error on the walls.

Tolerance 2 % (the issue's): with importance off over all vertices, with importance on over
the vertices the camera sees (in the frame, facing it, unoccluded).
"""
import json
import os

import bpy
import numpy as np
import pytest

from bl_helpers import colors, configure, cornell

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
REFERENCE = os.path.join(ROOT, "tests", "data", "cornell_combined_16k.npz")
TOLERANCE = 0.02
# Solver settings for the comparison: what a user would pick for a final bake.
ERROR_THRESHOLD = 0.01
TIME_LIMIT = 120.0
MAX_ELEMENTS = 0  # the add-on's default (from the memory), not the plumbing tests' small budget

pytestmark = pytest.mark.skipif(not os.path.exists(REFERENCE), reason="Cornell reference not made yet")


def rel_rms(ours, ref):
    return float(np.sqrt(np.mean((ours - ref) ** 2)) / np.sqrt(np.mean(ref ** 2)))


def load_reference():
    d = np.load(REFERENCE)
    names = [str(n) for n in d["object_names"]]
    return {name: d["combined"][d["object_index"] == i] for i, name in enumerate(names)}, \
        {name: d["positions"][d["object_index"] == i] for i, name in enumerate(names)}


def camera_visible(objs):
    """Per object, which vertices the scene camera sees (frame, front side, unoccluded)."""
    from bpy_extras.object_utils import world_to_camera_view

    scene = bpy.context.scene
    cam = scene.camera
    depsgraph = bpy.context.evaluated_depsgraph_get()
    eye = np.array(cam.matrix_world.translation)
    out = {}
    for name, ob in objs.items():
        if name in ("camera", "light"):
            continue
        me = ob.data
        vis = np.zeros(len(me.vertices), bool)
        for v in me.vertices:
            p = ob.matrix_world @ v.co
            x, y, z = world_to_camera_view(scene, cam, p)
            if z <= 0 or not (0 <= x <= 1 and 0 <= y <= 1):
                continue
            n = (ob.matrix_world.to_3x3() @ v.normal)
            d = np.array(p) - eye
            dist = np.linalg.norm(d)
            if np.dot(np.array(n), -d) <= 0:
                continue
            hit, loc, *_ = scene.ray_cast(depsgraph, cam.matrix_world.translation,
                                          (p - cam.matrix_world.translation).normalized(), distance=dist - 1e-4)
            vis[v.index] = not hit
        out[name] = vis
    return out


def bake_and_compare(use_importance):
    objs = cornell(grid=8)
    configure(use_importance=use_importance, error_threshold=ERROR_THRESHOLD, time_limit=TIME_LIMIT,
              max_elements=MAX_ELEMENTS, selection="ALL")
    assert bpy.ops.radiosity.bake() == {"FINISHED"}
    ref, ref_pos = load_reference()
    visible = camera_visible(objs) if use_importance else None
    ours_all, ref_all, per_object = [], [], {}
    for name, ob in objs.items():
        if name in ("camera", "light"):
            continue
        pos = np.array([ob.matrix_world @ v.co for v in ob.data.vertices])
        np.testing.assert_allclose(pos, ref_pos[name], atol=1e-5)
        mask = visible[name] if visible is not None else slice(None)
        ours, theirs = colors(ob)[:, :3][mask], ref[name][mask]
        if len(ours):
            per_object[name] = f"{rel_rms(ours, theirs):.3f} (mean {ours.mean() / theirs.mean() - 1:+.3f})"
        ours_all.append(ours)
        ref_all.append(theirs)
    ours_all, ref_all = np.concatenate(ours_all), np.concatenate(ref_all)
    err = rel_rms(ours_all, ref_all)
    rep = json.loads(bpy.context.scene.radiosity.last_report)
    print(f"Cornell importance={use_importance}: relative RMS {err:.4f} over {len(ours_all)} vertices; "
          f"{rep['seconds']:.1f} s, {rep['elements']} elements, {rep['links']} links, error est. {rep['error']}; "
          f"per object: {per_object}")
    return err


# Measured 2026-12-18 03:30 UTC (6291903, two AVX2 EPYC cores): importance off 0.54 % over all 1215
# vertices in 34 s (42k elements); importance on 1.73 % over the 734
# camera-visible vertices in 33 s (45k elements); 7de9fc9 before visibility groups: 0.52 % and 1.66 %
# in 38 s each. (2026-12-13 on a Xeon, f19cefe: 0.60 %
# in 24 s and 1.45 % in 37 s.) Both bakes take about 70 s together.


def test_cornell_view_independent_agrees_with_cycles(fresh):
    err = bake_and_compare(use_importance=False)
    assert err <= TOLERANCE


def test_cornell_with_importance_agrees_on_visible_vertices(fresh):
    err = bake_and_compare(use_importance=True)
    assert err <= TOLERANCE
