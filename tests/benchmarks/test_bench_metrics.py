"""Fast checks of the benchmark's own arithmetic (no bpy, no solver run): the analytic references,
the error metrics, the time-to-reach interpolation the tables are built from, and the sweeps'
order, repeats and budgets."""
import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(HERE.parents[1]))

import bench_scenes  # noqa: E402

_spec = importlib.util.spec_from_file_location("bench_run", HERE / "run.py")
bench_run = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(bench_run)


def _receiver_average(quad):
    """Mean point-to-polygon form factor over the unit receiver square (Gauss-Legendre 40 x 40)."""
    x, w = np.polynomial.legendre.leggauss(40)
    x, w = (x + 1) / 2, w / 2
    X, Y = np.meshgrid(x, x)
    P = np.stack([X.ravel(), Y.ravel(), np.zeros(X.size)], 1)
    N = np.tile([0.0, 0.0, 1.0], (len(P), 1))
    return float((bench_scenes.point_polygon_ff(P, N, quad) * np.outer(w, w).ravel()).sum())


def test_contour_formula_matches_closed_form_area_factors():
    # Closed forms (issue 2): parallel coaxial unit squares at gap 1: 0.199825; perpendicular sharing
    # an edge: 0.200044. Quadrature of the pointwise formula reproduces them to 1e-5.
    assert _receiver_average([(0, 0, 1), (0, 1, 1), (1, 1, 1), (1, 0, 1)]) == pytest.approx(0.199825, abs=1e-5)
    assert _receiver_average([(1, 1, 0), (1, 1, 1), (0, 1, 1), (0, 1, 0)]) == pytest.approx(0.200044, abs=1e-5)


def test_edge_limit_of_the_perpendicular_scene_is_one_half():
    # A receiver vertex on the shared edge (not a corner) sees the emitter as a quarter-sphere wall: F -> 1/2.
    bs = bench_scenes.squares_perpendicular()
    pos, _, obj, keep = bench_scenes.vertex_table(bs)
    exact = bs.analytic(bs)
    edge = (obj == 0) & (np.abs(pos[:, 1] - 1) < 1e-12) & keep
    assert edge.sum() == 7
    assert np.allclose(exact[edge] / bench_scenes.SQUARE_LE, 0.5, atol=1e-6)


def test_time_to_reach_interpolates_in_log_log():
    pts = [(1.0, 0.08), (4.0, 0.02), (16.0, 0.005)]
    s, exact = bench_run.time_to_reach(pts, 0.01)
    assert exact and s == pytest.approx(8.0)  # halfway in log between 4 s (2 %) and 16 s (0.5 %)
    assert bench_run.time_to_reach(pts, 0.1) == (1.0, False)  # already below at the first run
    assert bench_run.time_to_reach(pts, 0.001) is None


def test_noise_correction_and_relative_rms():
    r = np.ones((10, 3))
    x = r * 1.03
    m = np.ones(10, bool)
    assert bench_run.rel_rms(x, r, m) == pytest.approx(0.03)
    assert bench_run.corrected(0.05, 0.03) == pytest.approx(0.04)
    assert bench_run.corrected(0.01, 0.03) == 0.0


def test_scenes_convert_to_solver_input():
    for name, make in bench_scenes.SCENES.items():
        bs = make()
        scene, pts, corner_vertex, nv = bench_scenes.to_solver(bs)
        pos, nrm, _, keep = bench_scenes.vertex_table(bs)
        assert nv == len(pos) and keep.any(), name
        assert len(pts.positions) == 4 * sum(len(o.faces) for o in bs.objects), name
        # each corner's normal agrees with its vertex's normal (planar faces), so the POINT average is well posed
        assert (np.einsum("ij,ij->i", pts.normals, nrm[corner_vertex]) > 0.99).all(), name
        assert bench_scenes.triangle_count(bs) <= 8000, name  # the furnished interior (issue 7) is the largest


def test_scaling_interior_is_well_posed_for_cycles():
    """bench_scale's interior at 3 rooms: object names unique (the Cycles bake selects by object),
    no two faces coincide (coincident sheets, as the doorway walls once were, bake black in Cycles:
    its rays start on the other sheet; centroids compared to 1e-9 m, far below the 10 cm walls),
    and every face's baked side faces into the building (the shell once faced out, so its vertices
    baked the unlit outside): 1 cm along the normal from each centroid stays inside the rooms."""
    import bench_scale

    bs = bench_scale.interior_bench(3, 4)
    names = [o.name for o in bs.objects]
    assert len(set(names)) == len(names)
    quads = np.concatenate([np.asarray(o.vertices)[np.asarray(o.faces)] for o in bs.objects])
    cent = quads.mean(axis=1)
    assert len(np.unique(np.round(cent, 9), axis=0)) == len(cent)
    nrm = np.cross(quads[:, 1] - quads[:, 0], quads[:, 3] - quads[:, 0])
    p = cent + 0.01 * nrm / np.linalg.norm(nrm, axis=1, keepdims=True)
    L, W, H = bench_scale.ROOM
    assert ((p > 0) & (p < [3 * L, W, H])).all()
    scene, *_ = bench_scenes.to_solver(bs)
    assert len(scene.triangles) == 2 * len(cent)


def test_scale_targets_from_a_single_cycles_count():
    """bench_scale_cycles.targets with one Cycles sample count (it once needed two): the seen grids'
    spp for 1 % follow 1/sqrt(spp) from that bake (2 % at 1000 spp -> 4000 spp), and the whole
    scene's seconds per spp are that bake's own (fixed costs included: an upper bound)."""
    import bench_scale_cycles

    rows = [{"method": "Cycles", "param": 1000, "seconds": 10.0, "err_view": 0.02, "peak_mb": 100},
            {"method": "ours", "param": 0.2, "seconds": 5.0, "err_view": 0.008, "peak_mb": 500}]
    t = bench_scale_cycles.targets(rows, vertex_ratio=3.0)["0.01"]
    assert t["cycles_spp"] == pytest.approx(4000)
    assert t["cycles_seen_s"] == pytest.approx(40.0) and not t["cycles_seen_measured"]
    assert t["cycles_whole_s"] == pytest.approx(120.0)
    assert t["ours_s"] == pytest.approx(5.0) and t["ours_peak_mb"] == 500


def test_sweep_takes_turns_repeats_short_runs_and_stops_each_method_at_its_budget():
    # fake runs: method a takes 1 s per param step, b 4 s; a time-limited run is not repeatable
    cost = {"a": [1.0, 2.0, 3.0], "b": [4.0, 8.0, 16.0]}
    calls, rows, clock = [], {}, [0.0]

    def run(m, k, spent):
        calls.append((m, k, spent))
        return (m, k), not (m == "a" and k == 2)

    def record(m, k, res, times):
        rows[(m, k)] = bench_run.timing(times)

    # the run's own time, not the wall clock: repeats come out 1.0, 1.1, 1.2 x the cost
    times_seen = {}

    def seconds_of(res):
        n = times_seen[res] = times_seen.get(res, -1) + 1
        return cost[res[0]][res[1]] * (1.0 + 0.1 * n)

    bench_run.sweep(["a", "b"], [0, 1, 2], 14.0, 1.5, run, record, lambda *a: None, 3, seconds_of=seconds_of)
    # turns at each param; repeats after both first runs; b stops at k = 2 (12 + 1.5 x 8 > 14)
    assert [c[:2] for c in calls] == [("a", 0), ("b", 0), ("a", 0), ("b", 0), ("a", 0), ("b", 0),
                                      ("a", 1), ("b", 1), ("a", 1), ("b", 1), ("a", 1), ("b", 1),
                                      ("a", 2)]
    # a repeat gets the time limit of its first run: the budget spent before it
    assert [c[2] for c in calls[:6]] == [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    assert calls[8][2] == 1.0 and calls[9][2] == 4.0
    assert rows[("a", 0)] == {"seconds": 1.1, "runs": 3, "seconds_min": 1.0, "seconds_max": 1.2}
    assert rows[("a", 2)]["runs"] == 1  # time limited: timed once
    assert ("b", 2) not in rows
