"""Each Blender light type against a Cycles bake of a lit plane (tests/data/lights, 4096 spp).

Tolerance 2 % relative RMS over vertices brighter than 2 % of the maximum (the
issue's bar); Cycles' own noise there is ~0.01 % (docs/cycles-units.md), so
the margin is for our shadow-ray stratification, not for unit mistakes (those
are off by 27 % or more).
"""
import json
from pathlib import Path

import numpy as np
import pytest

from scenes import Builder
from solver import AreaLight, BakePoints, PointLight, Settings, SpotLight, SunLight, bake

DATA = Path(__file__).resolve().parents[1] / "data" / "lights"
NAMES = ["point", "spot", "sun", "area_square", "area_disk", "area_rectangle", "area_ellipse", "world",
         "mesh_emitter"]


def light_scene(p):
    colour = np.asarray(p["color"], float)
    b = Builder().grid((-2, -2, 0), (4, 0, 0), (0, 4, 0), n=20, rho=(p["albedo"],) * 3)
    lights, env = [], np.zeros(3)
    kind = p["type"]
    if kind == "POINT":
        lights.append(PointLight(np.array(p["position"]), colour * p["power"], p["radius"], p["use_soft_falloff"]))
    elif kind == "SPOT":
        lights.append(SpotLight(np.array(p["position"]), np.array(p["direction"]), colour * p["power"], p["radius"],
                                p["spot_size"], p["spot_blend"], p["use_soft_falloff"]))
    elif kind == "SUN":
        lights.append(SunLight(np.array(p["direction"]), colour * p["strength"], p["angle"]))
    elif kind == "AREA":
        axes = np.array(p["axes"], float)
        axes = np.stack([axes[0], axes[1], np.array(p["direction"])])
        lights.append(AreaLight(np.array(p["position"]), axes, colour * p["power"], p["shape"], p["size_x"],
                                p["size_y"]))
    elif kind == "WORLD":
        env = colour * p["strength"]
    elif kind == "MESH":
        q = np.array(p["quad"], float)
        b.grid(q[0], q[1] - q[0], q[3] - q[0], n=1, rho=(0, 0, 0), emit=tuple(colour * p["strength"]))
    return b.scene(lights=lights, environment=env)


@pytest.mark.parametrize("name", NAMES)
def test_light_matches_cycles(name):
    d = np.load(DATA / f"{name}.npz")
    p = json.loads(str(d["params"]))
    scene = light_scene(p)
    pos = d["positions"]
    # the plane's triangles are the first 800; find the one under each vertex
    cent = scene.vertices[scene.triangles[:800]].mean(axis=1)
    tri = np.argmin(((pos[:, None, :2] - cent[None, :, :2]) ** 2).sum(-1), axis=1)
    pts = BakePoints(pos, d["normals"], tri)
    res = bake(scene, pts, Settings(use_importance=False))
    ref = d["lighting"]
    mask = ref.max(axis=1) > 0.02 * ref.max()
    rms = np.sqrt(np.mean((res.lighting[mask] - ref[mask]) ** 2)) / np.sqrt(np.mean(ref[mask] ** 2))
    assert rms < 0.02, f"{name}: relative RMS {rms:.4f}"
    comb_ref = d["combined"]
    rms_c = np.sqrt(np.mean((res.combined[mask] - comb_ref[mask]) ** 2)) / np.sqrt(np.mean(comb_ref[mask] ** 2))
    assert rms_c < 0.02, f"{name}: COMBINED relative RMS {rms_c:.4f}"
