"""The scaling interior against Cycles (issue 7): in-view error, time and peak memory, ours and Cycles'.

    python tests/benchmarks/bench_scale_cycles.py [--rooms 3 13 53] [--cells 16] [--errors 0.04 0.01]
        [--samples 256 1024 4096] [--reference-samples 32768] [--no-importance] [--out JSON]

The scene is bench_scale.py's row of furnished rooms (one object per grid), at each size given.
Its camera sees some 660 vertices on some twenty grids in the first rooms. Cycles bakes only
those grids, with every object taking part in the light transport:

* the reference: two bakes of half of --reference-samples spp each (seeds 11 and 12), made when
  missing (8 minutes at 32768 spp on 1026 vertices here) and kept in
  tests/data/benchmarks/interior<rooms>x<cells>.npz (bench_reference.py's format plus the names of
  the baked objects);
* a sweep at --samples spp (seed 1), after an untimed 1-spp warm-up;
* the cost of a whole-scene Cycles bake, extrapolated: the seen grids' seconds per spp (between
  the sweep's two largest bakes) times the whole scene's vertices over theirs, at the spp the seen
  grids need for an in-view error (past the sweep, their error falls as 1 / sqrt(spp)). Measuring
  it is out of reach: Blender bakes the selected objects one by one and syncs the scene for each
  (some 1 s apiece here), and the scene has 1530 objects.

Ours bakes every vertex of the scene (the add-on's default: importance on, the final gather where
the camera looks); with --no-importance also without importance ("ours, no importance": every
point gathered, refinement everywhere), for the importance gain as the share of the scene the
camera sees shrinks with the rooms. Each bake runs in its own process, so the peak resident memory is its own
(Cycles' includes bpy and the Blender scene). Errors are run.py's: relative RMS over the in-view
vertices (POINT domain, emitters left out), corrected by the reference's own noise. Prints a table
per size, then time and memory to 2 % and 1 % in view per size and the fitted exponents.
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))
sys.path[:0] = [ROOT, HERE]

import bench_reference  # noqa: E402
import bench_scale  # noqa: E402
import bench_scenes  # noqa: E402
from run import metrics, pct, time_to_reach  # noqa: E402

CYCLES_SEED = 1
TARGETS = (0.02, 0.01)
OURS = ("ours", "ours, no importance")


def seen_grids(bs):
    """(vertex_table, in-view mask, indices of the objects holding an in-view vertex, their rows)."""
    pos, nrm, obj, keep = bench_scenes.vertex_table(bs)
    view = bench_scenes.visible_vertices(bs) & keep
    baked = np.unique(obj[view])
    return (pos, nrm, obj, keep), view, baked, np.isin(obj, baked)


def peak_mb():
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


# --------------------------------------------------------------------------- child processes


def child_ours(rooms, cells, eps, out, importance=True):
    from solver import Settings, bake

    bs = bench_scale.interior_bench(rooms, cells)
    *_, rows = seen_grids(bs)
    scene, pts, corner_vertex, nv = bench_scenes.to_solver(bs)
    t0 = time.perf_counter()
    res = bake(scene, pts, Settings(use_importance=importance, error_threshold=eps))
    dt = time.perf_counter() - t0
    x = bench_scenes.average_to_vertices(res.combined, corner_vertex, nv)
    np.save(out, x[rows])
    tot = res.report["totals"]
    return {"seconds": dt, "peak_mb": peak_mb(), "triangles": len(scene.triangles), "points": len(pts.positions),
            "elements": tot["elements"], "links": tot["links"], "estimated_error": tot["estimated_error"],
            "stop": res.report["stop_reason"]}


def child_cycles(rooms, cells, bakes, out):
    """bakes: [(spp, seed)] of the seen grids, after an untimed 1-spp warm-up (it loads the kernels)."""
    from bench_cycles import CyclesBaker

    bs = bench_scale.interior_bench(rooms, cells)
    _, _, baked, _ = seen_grids(bs)
    t0 = time.perf_counter()
    baker = CyclesBaker(bs, bake_objects=list(baked))
    built = time.perf_counter() - t0
    baker.bake(1, CYCLES_SEED + 1000)
    results, values = [], {}
    for k, (spp, seed) in enumerate(bakes):
        x, dt = baker.bake(spp, seed)
        results.append({"spp": spp, "seed": seed, "seconds": dt})
        values[f"v{k}"] = x.astype(np.float32)
        print(f"  Cycles {spp} spp seed {seed}: {dt:.1f} s", file=sys.stderr, flush=True)
    np.savez(out, **values)
    return {"bakes": results, "build_seconds": built, "peak_mb": peak_mb()}


def spawn(rooms, cells, *extra):
    """Run this script as a child for one size; its last stdout line is JSON."""
    cmd = [sys.executable, __file__, "--rooms", str(rooms), "--cells", str(cells), *map(str, extra)]
    out = subprocess.run(cmd, stdout=subprocess.PIPE, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


# --------------------------------------------------------------------------- the run


def reference(rooms, cells, samples, bs, baked, log):
    """The stored reference of the seen grids (made now if missing, for other grids or fewer samples)."""
    path = bench_reference.path_for(bs.name)
    names = [bs.objects[k].name for k in baked]
    if os.path.exists(path):
        d = np.load(path)
        p = json.loads(str(d["params"]))
        if p.get("objects") == names and p["samples"] >= samples:
            return d["a"].astype(float), d["b"].astype(float), p
        log(f"{os.path.relpath(path, ROOT)} is for other grids or fewer samples: making it again")
    with tempfile.TemporaryDirectory() as tmp:
        f = os.path.join(tmp, "ref.npz")
        r = spawn(rooms, cells, "--child-cycles", json.dumps([[samples // 2, s] for s in bench_reference.SEEDS]), f)
        d = np.load(f)
        a, b = d["v0"], d["v1"]
    p = {"samples": samples, "seeds": list(bench_reference.SEEDS), "seconds": [x["seconds"] for x in r["bakes"]],
         "quantity": "combined", "bounces": bs.bounces, "objects": names,
         "made": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())}
    os.makedirs(os.path.dirname(path), exist_ok=True)
    np.savez_compressed(path, a=a, b=b, params=np.array(json.dumps(p)))
    log(f"wrote {os.path.relpath(path, ROOT)} ({os.path.getsize(path)} bytes)")
    return a.astype(float), b.astype(float), p


def scored(x, ref, keep, view):
    """run.py's metrics plus the bias: the in-view sum of x over the reference's."""
    m = metrics(x, ref, keep, view)
    v = keep & view
    m["bias_view"] = float(x[v].sum() / ref.values[v].sum() - 1.0)
    return m


def run_size(rooms, args, log):
    """Ours at every threshold and Cycles' sweep on one size: rows and the facts of the size."""
    bs = bench_scale.interior_bench(rooms, args.cells)
    (pos, _, obj, keep), view, baked, rows = seen_grids(bs)
    size = {"rooms": rooms, "triangles": bench_scenes.triangle_count(bs), "vertices": int(len(pos)),
            "in_view": int(view.sum()), "cycles_vertices": int(rows.sum()), "title": bs.title}
    log(f"{bs.name}: {size['triangles']} triangles, {len(pos)} vertices; the camera sees {size['in_view']} of them "
        f"on {len(baked)} grids ({size['cycles_vertices']} vertices): Cycles bakes those")
    a, b, p = reference(rooms, args.cells, args.reference_samples, bs, baked, log)
    ref = bench_reference.Reference(0.5 * (a + b), f"Cycles {p['samples']} spp (seeds {p['seeds'][0]}+{p['seeds'][1]})",
                                    noise=0.5 * np.abs(a - b), params=p)
    size.update(reference=ref.kind, noise_view=ref.noise_rel_rms(view[rows]))
    keep_r, view_r = keep[rows], view[rows]
    out_rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for eps in args.errors:
            for method in OURS if args.no_importance else OURS[:1]:
                f = os.path.join(tmp, f"ours{eps}.npy")
                extra = ["--child-no-importance"] if method != "ours" else []
                r = spawn(rooms, args.cells, "--child-ours", eps, *extra, f)
                m = scored(np.load(f), ref, keep_r, view_r)
                out_rows.append({"method": method, "param": eps, **r, **m})
                log(f"{method} eps {eps}: {r['seconds']:.1f} s, {r['peak_mb']:.0f} MB, in view {pct(m['err_view'])} "
                    f"(raw {pct(m['err_view_raw'])}), estimated {pct(r['estimated_error'])}")
        bakes = [[s, CYCLES_SEED] for s in args.samples]
        f = os.path.join(tmp, "cycles.npz")
        r = spawn(rooms, args.cells, "--child-cycles", json.dumps(bakes), f)
        d = np.load(f)
        for k, bk in enumerate(r["bakes"]):
            m = scored(d[f"v{k}"].astype(float), ref, keep_r, view_r)
            out_rows.append({"method": "Cycles", "param": bk["spp"], "seconds": bk["seconds"],
                             "peak_mb": r["peak_mb"], **m})
            log(f"Cycles {bk['spp']} spp: {bk['seconds']:.1f} s, in view {pct(m['err_view'])} "
                f"(raw {pct(m['err_view_raw'])})")
    size.update(rows=out_rows, targets=targets(out_rows, len(pos) / rows.sum()))
    return size


def targets(out_rows, vertex_ratio):
    """Per target in-view error: our time and peak memory, Cycles' time on the seen grids (measured,
    or from 1/sqrt(spp) past the sweep) and on the whole scene (the seen grids' seconds per spp
    times vertex_ratio, at the spp they need)."""
    cyc = [r for r in out_rows if r["method"] == "Cycles"]
    ours = [r for r in out_rows if r["method"] == "ours"]
    big = max(cyc, key=lambda r: r["param"])
    sweep = [(r["param"], r["seconds"]) for r in sorted(cyc, key=lambda r: r["param"])]
    (s0, t0), (s1, t1) = sweep[-2:] if len(sweep) > 1 else [(0, 0.0)] + sweep  # one count: its fixed costs too
    per_spp = (t1 - t0) / (s1 - s0) if t1 > t0 else t1 / s1  # small scenes: fixed costs swamp the slope
    out = {}
    for target in TARGETS:
        to = time_to_reach([(r["seconds"], r["err_view"]) for r in ours], target)
        first = next((r for r in sorted(ours, key=lambda r: r["seconds"]) if r["err_view"] <= target), None)
        tc = time_to_reach([(r["seconds"], r["err_view"]) for r in cyc], target)
        spp = big["param"] * (big["err_view"] / target) ** 2
        plain = time_to_reach([(r["seconds"], r["err_view"]) for r in out_rows if r["method"] == OURS[1]], target)
        out[str(target)] = {"ours_s": to[0] if to else None, "ours_at_or_before": bool(to and not to[1]),
                            "plain_s": plain[0] if plain else None, "plain_at_or_before": bool(plain and not plain[1]),
                            "ours_peak_mb": first["peak_mb"] if first else None,
                            "cycles_seen_s": tc[0] if tc else big["seconds"] * spp / big["param"],
                            "cycles_seen_measured": tc is not None, "cycles_spp": spp,
                            "cycles_whole_s": per_spp * spp * vertex_ratio}
    return out


def size_table(size):
    lines = [f"**{size['rooms']} rooms, {size['triangles']} triangles**, {size['vertices']} vertices, "
             f"{size['in_view']} in view; reference {size['reference']} on the {size['cycles_vertices']} vertices "
             f"of the seen grids, in-view noise {pct(size['noise_view'])}", "",
             "| method | setting | seconds | peak MB | in-view error | raw | bias | estimated |",
             "|---|---|---|---|---|---|---|---|"]
    for r in size["rows"]:
        ours = r["method"] in OURS
        lines.append(f"| {r['method']} | {'ε ' + str(r['param']) if ours else str(r['param']) + ' spp, seen grids'} | "
                     f"{r['seconds']:.1f} | {r['peak_mb']:.0f} | {pct(r['err_view'])} | {pct(r['err_view_raw'])} | "
                     f"{r['bias_view'] * 100:+.2f} % | "
                     f"{pct(r['estimated_error']) if ours else '–'} |")
    return "\n".join(lines)


def summary(sizes):
    plain = any(r["method"] == OURS[1] for z in sizes for r in z["rows"])
    lines = ["| rooms | triangles | in-view error | ours s | ours peak MB | Cycles s, seen grids | seen / ours | "
             "Cycles s, whole scene (extrapolated) | whole / ours |" + (" no importance s | importance gain |" if plain else ""),
             "|---|---|---|---|---|---|---|---|---|" + ("---|---|" if plain else "")]
    for z in sizes:
        for target, t in z["targets"].items():
            o = "not reached" if t["ours_s"] is None else f"{'≤ ' if t['ours_at_or_before'] else ''}{t['ours_s']:.0f}"
            c = f"{t['cycles_seen_s']:.0f}" if t["cycles_seen_measured"] else f"~{t['cycles_seen_s']:.0f} (1/√spp)"
            ge = "≥ " if t["ours_at_or_before"] else ""
            seen, ratio = (("–", "–") if t["ours_s"] is None else
                           (f"{ge}{t['cycles_seen_s'] / t['ours_s']:.1f}×", f"{ge}{t['cycles_whole_s'] / t['ours_s']:.0f}×"))
            mb = "–" if t["ours_peak_mb"] is None else f"{t['ours_peak_mb']:.0f}"
            lines.append(f"| {z['rooms']} | {z['triangles']} | {pct(float(target))} | {o} | {mb} | {c} | {seen} | "
                         f"~{t['cycles_whole_s']:.0f} ({t['cycles_spp']:.0f} spp) | {ratio} |" +
                         (f" {gain_text(t)} |" if plain else ""))
    if len(sizes) >= 2:
        tri = np.log([z["triangles"] for z in sizes])
        for eps in sorted({r["param"] for r in sizes[0]["rows"] if r["method"] == "ours"}, reverse=True):
            secs = [next(r["seconds"] for r in z["rows"] if r["method"] == "ours" and r["param"] == eps) for z in sizes]
            mem = [next(r["peak_mb"] for r in z["rows"] if r["method"] == "ours" and r["param"] == eps) for z in sizes]
            lines.append(f"\nours at ε {eps}: time ~ triangles^{np.polyfit(tri, np.log(secs), 1)[0]:.2f}, "
                         f"peak memory ~ triangles^{np.polyfit(tri, np.log(mem), 1)[0]:.2f}")
    return "\n".join(lines)


def gain_text(t):
    """'no importance s | importance gain' cells: time to the target without importance, over ours."""
    p, o = t.get("plain_s"), t["ours_s"]
    if p is None:
        return "not reached | –"
    at = "≤ " if t["plain_at_or_before"] else ""
    if o is None:
        return f"{at}{p:.0f} | < 1×"
    # both at their first bake: the ratio of those bakes' times (neither is exact)
    ge = "~" if t["plain_at_or_before"] and t["ours_at_or_before"] else ("≥ " if t["ours_at_or_before"] else
                                                                            "≤ " if t["plain_at_or_before"] else "")
    return f"{at}{p:.0f} | {ge}{p / o:.1f}×"


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--rooms", type=int, nargs="+", default=[3, 13, 53], help="sizes, in rooms")
    ap.add_argument("--cells", type=int, default=16)
    ap.add_argument("--errors", type=float, nargs="+", default=[0.04, 0.01], help="our error thresholds")
    ap.add_argument("--samples", type=int, nargs="+", default=[256, 1024, 4096], help="Cycles' sweep")
    ap.add_argument("--reference-samples", type=int, default=32768)
    ap.add_argument("--out", help="write the results as JSON")
    ap.add_argument("--no-importance", action="store_true", help="our bakes also without importance (the gain)")
    ap.add_argument("--child-ours", type=float, help=argparse.SUPPRESS)
    ap.add_argument("--child-no-importance", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--child-cycles", help=argparse.SUPPRESS)
    ap.add_argument("child_out", nargs="?", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child_ours is not None:
        print(json.dumps(child_ours(args.rooms[0], args.cells, args.child_ours, args.child_out,
                                    not args.child_no_importance)))
        return
    if args.child_cycles is not None:
        print(json.dumps(child_cycles(args.rooms[0], args.cells, json.loads(args.child_cycles), args.child_out)))
        return

    def log(msg):
        print(msg, file=sys.stderr, flush=True)

    sizes = []
    for rooms in args.rooms:
        sizes.append(run_size(rooms, args, log))
        print(size_table(sizes[-1]) + "\n", flush=True)
        if args.out:
            with open(args.out, "w") as fh:
                json.dump(sizes, fh, indent=1)
    print(summary(sizes))


if __name__ == "__main__":
    main()
