"""The ``radiosity_bake`` CLI command, called as Blender would: handler(argv) -> exit code."""
import json
import os

import bpy
import pytest

from bl_helpers import colors, cornell, lamp_over_floor, snapshot


@pytest.fixture
def handler(mod):
    return mod("operators.cli").handler


def test_cli_bakes_reports_and_saves(fresh, handler, tmp_path, capsys):
    objs = cornell()
    report, out = tmp_path / "report.json", tmp_path / "out.blend"
    code = handler(["--no-importance", "--error", "0.06", "--max-elements", "400", "--quantity", "lighting", "--report", str(report),
                    "--output", str(out)])
    assert code == 0, capsys.readouterr().err
    assert "radiosity_bake: baked 'Radiosity' on 8 object(s)" in capsys.readouterr().out
    s = bpy.context.scene.radiosity
    assert (s.quantity, s.use_importance, s.error_threshold) == ("LIGHTING", False, pytest.approx(0.06))
    assert json.loads(report.read_text())["summary"]["quantity"] == "LIGHTING"
    assert out.exists() and bpy.data.filepath == ""  # saved as a copy
    baked = colors(objs["floor"]).copy()
    bpy.ops.wm.open_mainfile(filepath=str(out))
    assert (colors(bpy.data.objects["floor"]) == baked).all()


def test_cli_time_limit_and_importance_with_camera(fresh, handler, capsys, tmp_path):
    cornell()
    report = tmp_path / "report.json"
    assert handler(["--time-limit", "5", "--error", "0.06", "--max-elements", "400", "--quiet",
                    "--report", str(report)]) == 0
    assert capsys.readouterr().out.count("\n") == 1  # only the closing line
    # with importance, the points no camera sees are not gathered, and the report says so
    summary = json.loads(report.read_text())["summary"]
    assert summary["use_importance"] and not summary["gather_unseen"]
    assert any("no camera sees" in str(x) for x in summary["skipped"]), summary["skipped"]
    assert handler(["--error", "0.06", "--max-elements", "400", "--quiet", "--gather-unseen",
                    "--report", str(report)]) == 0
    summary = json.loads(report.read_text())["summary"]
    assert bpy.context.scene.radiosity.gather_unseen and summary["gather_unseen"]
    assert not any("no camera sees" in str(x) for x in summary["skipped"]), summary["skipped"]


def test_cli_threads(fresh, handler, capsys, tmp_path):
    """--threads reaches the solver (its report's settings); 0, the default, is all the cores;
    out of range is a one-line error before any work."""
    cornell()
    report = tmp_path / "report.json"
    assert handler(["--error", "0.06", "--max-elements", "400", "--quiet", "--threads", "1",
                    "--report", str(report)]) == 0
    assert json.loads(report.read_text())["solver"]["settings"]["threads"] == 1
    assert handler(["--error", "0.06", "--max-elements", "400", "--quiet", "--threads", "0",
                    "--report", str(report)]) == 0
    assert json.loads(report.read_text())["solver"]["settings"]["threads"] == (os.cpu_count() or 2)
    capsys.readouterr()
    assert handler(["--threads", "-2"]) == 1
    assert "--threads must be a whole number in [0, 1024]" in capsys.readouterr().err


def test_cli_domain_sets_whether_the_estimate_averages_corners(fresh, handler, tmp_path):
    """The POINT domain writes the mean of a vertex's corners, so the estimate's noise part is
    that of the means (solver.Settings.average_corners); the CORNER domain writes every corner."""
    cornell()
    report = tmp_path / "report.json"
    for domain, averaged in (("point", True), ("corner", False)):
        assert handler(["--error", "0.06", "--max-elements", "400", "--quiet", "--domain", domain,
                        "--report", str(report)]) == 0
        rep = json.loads(report.read_text())["solver"]
        assert rep["settings"]["average_corners"] is averaged
        if not averaged:
            assert rep["estimate"]["noise"] == rep["estimate"]["noise_points"]


def test_cli_failure_is_one_line_and_nonzero(fresh, handler, capsys):
    lamp_over_floor()
    before = snapshot()
    assert handler(["--target", "texture"]) == 1  # the meshes have no UV map
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "has no UV map" in err
    assert snapshot() == before


def test_cli_no_emitter(fresh, handler, capsys):
    bpy.ops.mesh.primitive_plane_add()
    assert handler(["--no-importance"]) == 1
    assert "nothing emits light" in capsys.readouterr().err


def test_cli_bad_arguments(fresh, handler, capsys):
    assert handler(["--quantity", "glossy"]) == 2
    assert "invalid choice" in capsys.readouterr().err
