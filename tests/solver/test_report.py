"""The run report: JSON, the series behind error-vs-time, and what was left out and why."""
import json

import numpy as np

from scenes import Builder, centroid_points
from solver import PointLight, Settings, bake


def lit_box(rho=(0.5, 0.5, 0.5), lights=()):
    b = Builder().box((0, 0, 0), (1, 1, 1), n=1, rho=rho)
    b.grid((0.4, 0.4, 0.99), (0, 0.2, 0), (0.2, 0, 0), n=1, rho=(0, 0, 0), emit=(5.0, 5.0, 5.0))
    return b.scene(lights=list(lights))


def test_report_is_json_with_an_iteration_series():
    s = lit_box()
    r = bake(s, centroid_points(s), Settings(use_importance=False))
    rep = json.loads(json.dumps(r.report))
    assert rep["iterations"], "no iterations recorded"
    for it in rep["iterations"]:
        for key in ("seconds", "elements", "links", "rays", "estimated_error", "residual"):
            assert key in it
    assert rep["totals"]["rays"] > 0 and rep["totals"]["elements"] >= len(s.triangles)


def test_grey_scene_without_lights_or_world_skips_that_work():
    s = lit_box()
    r = bake(s, centroid_points(s), Settings(use_importance=False))
    skipped = {d["what"] for d in r.report["skipped"]}
    assert {"colour", "lights", "environment", "importance"} <= skipped


def test_coloured_scene_with_a_light_solves_three_channels():
    s = lit_box(rho=(0.7, 0.4, 0.2), lights=[PointLight(np.array([0.5, 0.5, 0.5]), np.array([10.0, 10, 10]))])
    r = bake(s, centroid_points(s), Settings(use_importance=False))
    skipped = {d["what"] for d in r.report["skipped"]}
    assert "colour" not in skipped and "lights" not in skipped
    assert r.combined[:, 0].mean() > r.combined[:, 2].mean()  # red walls stay red
