"""Error against run time: our bake vs Cycles' vertex bake on the benchmark scenes (issue 5).

    .venv/bin/python tests/benchmarks/run.py                 # full run -> out/benchmarks/
    .venv/bin/python tests/benchmarks/run.py --quick         # smoke run: 3 small scenes, 1 threshold, 2 sample counts
    .venv/bin/python tests/benchmarks/run.py --docs          # full run, results into docs/benchmarks/ + docs/benchmarks.md
    .venv/bin/python tests/benchmarks/run.py --scenes cornell,furnace --budget 60

For every scene (tests/benchmarks/bench_scenes.py), in a subprocess of its own (a failing or hanging
scene is reported, the others still run):

* ours: ``solver.bake`` through the public API at falling error thresholds, importance on
  ("ours") and off ("ours, no importance"); the wall time is the whole ``bake()`` call;
* Cycles: ``bpy.ops.object.bake`` (COMBINED, or DIFFUSE Direct+Indirect without Color for the
  LIGHTING scenes) to the same vertices at 4x rising sample counts, seed 1, clamps off, adaptive
  sampling and denoising off; the wall time is the bake operator (after one untimed 1-spp warm-up
  that loads the kernels);
* each sweep stops when its time budget (``--budget`` seconds per method per scene) would be
  exceeded by the next, larger run;
* the methods take turns (ours with and without importance at each threshold), and a run under
  REPEAT_UNDER seconds is timed ``--repeats`` times (default 3) with the median shown, so that the
  host's drift in speed (~1.5x over an hour on a shared machine) does not decide a ratio.

Errors per bake, per vertex (POINT domain: the corners of a vertex averaged, as Cycles writes),
emitters left out: relative RMS ``|x - r|_2 / |r|_2`` over all RGB values of all scored vertices
("all") and of the vertices the camera sees ("in view"); the maximum relative deviation
``max |x - r| / r`` over vertices with r > 1 % of the scene's largest value; and per-vertex relative
RMS ``sqrt(mean(((x - r) / r)^2))`` (CSV only).  The reference ``r`` is analytic where one exists,
else a Cycles bake at high samples with other seeds (bench_reference.py); its own noise ``n`` is
measured and the errors in tables and plots are noise-corrected, ``sqrt(max(e^2 - n^2, 0))`` (the CSV
also has the raw values).  For our bakes the run report's final ``totals.estimated_error`` is set
against the measured error (in view when importance is on, all points when off).

Outputs (one run, one machine): ``results.csv``, ``<scene>.png`` (log-log error vs seconds, one
colour per method, solid = all points, dashed = in view), ``tables.md`` (time to reach 5/2/1/0.5 %
per method and the Cycles/ours ratio).  ``--docs`` writes them to docs/benchmarks/ and replaces the
block between ``<!-- bench:begin -->`` and ``<!-- bench:end -->`` in docs/benchmarks.md.
"""
from __future__ import annotations

import argparse
import csv
import json
import math
import os
import platform
import subprocess
import sys
import tempfile
import threading
import time
import traceback

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))
sys.path.insert(0, ROOT)
sys.path.insert(0, HERE)

THRESHOLDS = [0.04, 0.01, 0.004, 0.002, 0.001]
SAMPLES = [4, 16, 64, 256, 1024, 4096, 16384]
QUICK_SCENES = ["squares_parallel", "squares_perpendicular", "furnace"]
TARGETS = [0.05, 0.02, 0.01, 0.005]
CORNELL_BUDGET = 240.0
CYCLES_SEED = 1
REPEATS = 3  # a run under REPEAT_UNDER seconds is timed this many times, and the median counts
REPEAT_UNDER = 10.0
METHODS = ["ours", "ours, no importance", "Cycles"]
COLORS = {"ours": "tab:blue", "ours, no importance": "tab:green", "Cycles": "tab:red"}
CSV_FIELDS = ["scene", "method", "param", "seconds", "runs", "seconds_min", "seconds_max", "err_all", "err_view",
              "max_rel", "err_all_raw", "err_view_raw", "max_rel_raw", "pp_rel_all", "noise_all", "noise_view",
              "estimated_error", "est_over_measured", "elements", "links", "rays", "stop_reason", "n_all", "n_view",
              "reference"]


# --------------------------------------------------------------------------- metrics


def rel_rms(x, r, m):
    return float(np.linalg.norm(x[m] - r[m]) / max(np.linalg.norm(r[m]), 1e-300))


def corrected(e, noise):
    return float(math.sqrt(max(e * e - noise * noise, 0.0)))


def metrics(x, ref, keep, view):
    r = ref.values
    n_all, n_view = ref.noise_rel_rms(keep), ref.noise_rel_rms(view)
    e_all, e_view = rel_rms(x, r, keep), rel_rms(x, r, view)
    big = keep[:, None] & (r > 0.01 * r[keep].max())
    dev = np.abs(x - r)[big] / r[big]
    if ref.noise is not None:  # the part of the deviation the reference's own noise explains is not error
        dev_c = np.maximum(np.abs(x - r)[big] - ref.noise[big], 0) / r[big]
    else:
        dev_c = np.maximum(dev - (ref.noise_rel or 0.0), 0.0)
    ok = keep[:, None] & (r > 1e-6)
    return {"err_all": corrected(e_all, n_all), "err_view": corrected(e_view, n_view),
            "max_rel": float(dev_c.max()) if dev_c.size else float("nan"),
            "err_all_raw": e_all, "err_view_raw": e_view, "max_rel_raw": float(dev.max()) if dev.size else float("nan"),
            "pp_rel_all": float(np.sqrt(np.mean(((x - r)[ok] / r[ok]) ** 2))),
            "noise_all": n_all, "noise_view": n_view, "n_all": int(keep.sum()), "n_view": int(view.sum()),
            "reference": ref.kind}


def pct(x):
    """A fraction as a percentage with 3 significant digits (exact answers show as e.g. 0.0012 %)."""
    return "–" if x is None or not np.isfinite(x) else f"{x * 100:.3g} %"


def time_to_reach(points, target):
    """points: [(seconds, error)]; the first time the error is <= target, log-log interpolated between
    the last run above and the first run below.  (seconds, exact): exact False means 'at or before'
    (already the first run is below).  None if never reached."""
    pts = sorted((s, e) for s, e in points if s > 0 and np.isfinite(e))
    for k, (s, e) in enumerate(pts):
        if e <= target:
            if k == 0:
                return s, False
            s0, e0 = pts[k - 1]
            if e <= 0 or e0 <= target:
                return s, True
            f = (math.log(e0) - math.log(target)) / (math.log(e0) - math.log(e))
            return math.exp(math.log(s0) + f * (math.log(s) - math.log(s0))), True
    return None


def sweep(methods, params, budget, growth, run, record, failed, repeats, seconds_of=None):
    """Run each method at each param in turn (cheapest first) until its budget is spent.

    run(method, param, spent) -> (result, repeatable); record(method, param, result, times).
    Methods take turns at each param, so a drift of the host's speed (~1.5x over an hour on the
    shared machine) falls on all of them alike; a method stops when its next run, guessed at
    `growth` x its last, would take its spent time past `budget`. A run under REPEAT_UNDER
    seconds that is repeatable (same inputs, same seed: the same result; not one a time limit
    ended) is timed `repeats` times, the methods' repeats taking turns too, and its time is the
    median. Only first runs count against the budget. seconds_of(result) gives a run's time where
    the run times itself (Cycles: the bake operator alone); default: the wall time of run.
    """
    spent = {m: 0.0 for m in methods}
    last = {m: 0.0 for m in methods}
    live = list(methods)

    def timed(m, param, before):
        t0 = time.perf_counter()
        res, repeatable = run(m, param, before)
        return res, repeatable, time.perf_counter() - t0 if seconds_of is None else seconds_of(res)

    for param in params:
        done = []  # (method, result, times) of the runs at this param to repeat
        for m in list(live):
            if last[m] and spent[m] + growth * last[m] > budget:
                live.remove(m)
                continue
            try:
                res, repeatable, dt = timed(m, param, spent[m])
            except Exception as exc:  # noqa: BLE001 - reported, not fatal
                failed(m, param, exc)
                live.remove(m)
                continue
            spent[m] += dt
            last[m] = dt
            if repeats > 1 and repeatable and dt < REPEAT_UNDER:
                done.append((m, res, [dt]))
            else:
                record(m, param, res, [dt])
        for _ in range(repeats - 1):
            for m, _res, times in done:
                times.append(timed(m, param, spent[m] - times[0])[2])  # the first run's time limit
        for m, res, times in done:
            record(m, param, res, times)


def timing(times):
    """A row's time columns: the median of the timed runs, their count, min and max."""
    return dict(seconds=float(np.median(times)), runs=len(times), seconds_min=min(times), seconds_max=max(times))


def runs_text(times):
    return "1 run" if len(times) == 1 else f"median of {len(times)}, {min(times):.2f}-{max(times):.2f} s"


# --------------------------------------------------------------------------- worker (one scene)


def run_scene(name, thresholds, samples, budget, log, checkpoint=lambda res: None, repeats=REPEATS):
    import bench_reference
    import bench_scenes
    from solver import Settings, bake

    bs = bench_scenes.SCENES[name]()
    pos, nrm, obj, keep = bench_scenes.vertex_table(bs)
    view = bench_scenes.visible_vertices(bs) & keep
    ref = bench_reference.load(bs)
    if ref is None:  # not made inside a timed run: it takes minutes to an hour
        raise RuntimeError(f"no reference for {name}: run tests/benchmarks/bench_reference.py --scenes {name}")
    scene, pts, corner_vertex, nv = bench_scenes.to_solver(bs)
    info = {"scene": name, "title": bs.title, "triangles": bench_scenes.triangle_count(bs), "vertices": int(len(pos)),
            "scored": int(keep.sum()), "in_view": int(view.sum()), "reference": ref.kind, "quantity": bs.quantity,
            "noise_all": ref.noise_rel_rms(keep), "noise_view": ref.noise_rel_rms(view), "notes": bs.notes}
    rows, series, errors = [], {}, []
    partial = {"info": info, "rows": rows, "series": series, "errors": errors, "partial": True}
    checkpoint(partial)

    def ours(method, eps, spent):
        imp = method == "ours"
        res = bake(scene, pts, Settings(use_importance=imp, error_threshold=eps,
                                        time_limit=max(5.0, 0.5 * (budget - spent))))
        return res, res.report.get("stop_reason") != "time limit"

    def our_row(method, eps, res, times):
        x = bench_scenes.average_to_vertices(getattr(res, bs.quantity), corner_vertex, nv)
        m = metrics(x, ref, keep, view)
        rep = res.report
        tot = rep.get("totals", {})
        est = float(tot.get("estimated_error", float("nan")))
        measured = m["err_view"] if rep.get("importance") else m["err_all"]
        rows.append(dict(scene=name, method=method, param=eps, **timing(times), estimated_error=est,
                         est_over_measured=est / measured if measured > 0 else float("nan"),
                         elements=tot.get("elements"), links=tot.get("links"), rays=tot.get("rays"),
                         stop_reason=rep.get("stop_reason"), **m))
        series[f"{method} eps={eps}"] = [(it["seconds"], it["estimated_error"]) for it in rep.get("iterations", [])]
        checkpoint(partial)
        log(f"{name}: {method:20s} eps={eps:<6g} {rows[-1]['seconds']:7.2f} s  all {pct(m['err_all']):>9s}  "
            f"in view {pct(m['err_view']):>9s}  max {pct(m['max_rel']):>9s}  est {pct(est):>9s}  "
            f"({rep.get('stop_reason')}; {runs_text(times)})")

    def failed(method, param, exc):
        errors.append(f"{method} {param}: {type(exc).__name__}: {exc}")
        log(f"{name}: {errors[-1]}")

    sweep(["ours", "ours, no importance"], thresholds, budget, 1.5, ours, our_row, failed, repeats)

    try:
        from bench_cycles import CyclesBaker

        baker = CyclesBaker(bs)
        baker.bake(1, CYCLES_SEED + 1000)  # warm-up: kernels, untimed

        def cycles(method, spp, spent):
            x, dt = baker.bake(spp, CYCLES_SEED)
            return (x, dt), True

        def cycles_row(method, spp, out, times):
            m = metrics(out[0], ref, keep, view)
            rows.append(dict(scene=name, method="Cycles", param=spp, **timing(times), **m))
            checkpoint(partial)
            log(f"{name}: {'Cycles':20s} spp={spp:<6d} {rows[-1]['seconds']:7.2f} s  all {pct(m['err_all']):>9s}  "
                f"in view {pct(m['err_view']):>9s}  max {pct(m['max_rel']):>9s}  ({runs_text(times)})")

        sweep(["Cycles"], samples, budget, 4.0, cycles, cycles_row, failed, repeats,
              seconds_of=lambda out: out[1])
    except Exception as exc:  # noqa: BLE001
        errors.append(f"Cycles: {type(exc).__name__}: {exc}")
        log(f"{name}: {errors[-1]}")
    return {"info": info, "rows": rows, "series": series, "errors": errors}


# --------------------------------------------------------------------------- outputs


def fmt_time(t):
    if t is None:
        return "not reached"
    s, exact = t
    txt = f"{s:.3g} s" if s < 100 else f"{s:.0f} s"
    return txt if exact else "≤ " + txt


def ratio_text(tc, to, cyc_max, ours_max):
    """Cycles time / our time to the same error; bounds when a side got there at its first run
    ("<= t") or never (then its longest run bounds it)."""
    if to is None and tc is None:
        return "–"
    if to is None:
        return f"< {tc[0] / ours_max:.2g}× (ours: not reached in {ours_max:.3g} s)"
    if tc is None:
        return f"> {cyc_max / to[0]:.2g}× (Cycles: not reached in {cyc_max:.3g} s)"
    r = tc[0] / to[0]
    if tc[1] and to[1]:
        return f"{r:.2g}×"
    if to[1]:  # Cycles already below at its first run: its time is an upper bound
        return f"≤ {r:.2g}×"
    if tc[1]:  # ours already below at our first run
        return f"≥ {r:.2g}×"
    return f"~{r:.2g}× (both at first run)"


def tables(results):
    out = []
    summary = ["| scene | tris | scored / in view | reference (noise, all / in view) | Cycles to 2 % | ours to 2 % | ratio | Cycles to 1 % | ours to 1 % | ratio | est/measured (ours) |",
               "|---|---|---|---|---|---|---|---|---|---|---|"]
    for res in results:
        info = res.get("info", {"scene": res.get("scene")})
        name = info["scene"]
        out.append(f"### {name}: {info.get('title', '')}\n")
        if "rows" not in res:
            out.append(f"**Failed:** {res.get('failure', 'unknown error')}\n")
            summary.append(f"| {name} | – | – | – | failed | | | | | | |")
            continue
        rows = res["rows"]
        out.append(f"{info['triangles']} triangles, {info['vertices']} vertices ({info['scored']} scored, "
                   f"{info['in_view']} seen by the camera); budget {info.get('budget', 0):g} s per method; compared: {info['quantity'].upper()}; reference: "
                   f"{info['reference']} (its noise: {info['noise_all'] * 100:.2f} % all, "
                   f"{info['noise_view'] * 100:.2f} % in view; errors below are corrected for it). {info['notes']}.\n")
        for err in res.get("errors", []):
            out.append(f"- failed run: {err}")
        if res.get("errors"):
            out.append("")
        out.append("| method | error | " + " | ".join(f"time to {t * 100:g} %" for t in TARGETS)
                   + " | best error (time) | max rel. dev. at best |")
        out.append("|---|---|" + "---|" * len(TARGETS) + "---|---|")
        tt = {}
        for method in METHODS:
            mr = [r for r in rows if r["method"] == method]
            if not mr:
                continue
            for key, label in (("err_all", "all"), ("err_view", "in view")):
                pts = [(r["seconds"], r[key]) for r in mr]
                tt[method, key] = [time_to_reach(pts, t) for t in TARGETS]
                best = min(mr, key=lambda r: r[key])
                out.append(f"| {method} | {label} | " + " | ".join(fmt_time(x) for x in tt[method, key])
                           + f" | {pct(best[key])} ({best['seconds']:.3g} s) | {pct(best['max_rel'])} |")
        maxt = {m: max([r["seconds"] for r in rows if r["method"] == m], default=0.0) for m in METHODS}
        for ours in ("ours", "ours, no importance"):
            for key, label in (("err_all", "all"), ("err_view", "in view")):
                if ("Cycles", key) in tt and (ours, key) in tt:
                    out.append(f"| Cycles / {ours} | {label} | " + " | ".join(
                        ratio_text(c, o, maxt["Cycles"], maxt[ours]) for c, o in zip(tt["Cycles", key], tt[ours, key]))
                        + " | | |")
        if ("ours", "err_view") in tt and ("ours, no importance", "err_view") in tt:
            out.append("| no importance / ours (importance gain) | in view | " + " | ".join(
                ratio_text(c, o, maxt["ours, no importance"], maxt["ours"]).replace("Cycles", "no importance")
                for c, o in zip(tt["ours, no importance", "err_view"], tt["ours", "err_view"])) + " | | |")
        ours_rows = sorted((r for r in rows if r["method"].startswith("ours")
                            and np.isfinite(r.get("est_over_measured", np.nan))),
                           key=lambda r: r["method"] != "ours")  # with importance first (the sweeps take turns)
        if ours_rows:
            ratios = [r["est_over_measured"] for r in ours_rows]
            out.append("")
            out.append("Estimated / measured error of our bakes (final `totals.estimated_error` over the measured "
                       "error; in view with importance, all points without): "
                       + ", ".join(f"{r['method'].replace('ours, no importance', 'no imp.')} ε={r['param']:g}: "
                                   f"{pct(r['estimated_error'])} / {pct(r['err_view'] if r['method'] == 'ours' else r['err_all'])} = {r['est_over_measured']:.2g}"
                                   for r in ours_rows)
                       + f" (median {np.median(ratios):.2g}).")
        out.append(f"\n![{name}](benchmarks/{name}.png)\n")
        def cell(m, k, i):
            x = tt.get((m, k))
            return fmt_time(x[i]) if x else "–"
        i2, i1 = TARGETS.index(0.02), TARGETS.index(0.01)
        rk = "err_view"
        if ours_rows:
            q = np.array([r["est_over_measured"] for r in ours_rows])
            med = (f"median {np.median(q):.2g} (range {q.min():.2g} – {q.max():.2g}; "
                   f"{int(((q >= 0.5) & (q <= 2)).sum())} of {len(q)} within 2×)")
        else:
            med = "–"
        summary.append(
            f"| {name} | {info['triangles']} | {info['scored']} / {info['in_view']} | {info['reference']} "
            f"({info['noise_all'] * 100:.2f} / {info['noise_view'] * 100:.2f} %) | "
            f"{cell('Cycles', rk, i2)} | {cell('ours', rk, i2)} | "
            f"{ratio_text(tt.get(('Cycles', rk), [None] * 4)[i2], tt.get(('ours', rk), [None] * 4)[i2], maxt['Cycles'], maxt['ours']) if ('Cycles', rk) in tt and ('ours', rk) in tt else '–'} | "
            f"{cell('Cycles', rk, i1)} | {cell('ours', rk, i1)} | "
            f"{ratio_text(tt.get(('Cycles', rk), [None] * 4)[i1], tt.get(('ours', rk), [None] * 4)[i1], maxt['Cycles'], maxt['ours']) if ('Cycles', rk) in tt and ('ours', rk) in tt else '–'} | "
            f"{med} |")
    head = ["#### Summary (in-view error; ratio = Cycles time / our time to the same error, > 1 means we are faster)\n"]
    return "\n".join(head + summary + ["", "#### Per scene\n"] + out) + "\n"


def plot(res, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    info, rows = res["info"], res["rows"]
    fig, ax = plt.subplots(figsize=(9.0, 4.6), dpi=100)
    for method in METHODS:
        mr = sorted([r for r in rows if r["method"] == method], key=lambda r: r["seconds"])
        if not mr:
            continue
        t = [r["seconds"] for r in mr]
        for key, ls, lab in (("err_all", "-", "all"), ("err_view", "--", "in view")):
            y = [max(r[key], 1e-5) * 100 for r in mr]
            ax.plot(t, y, ls, marker="o", ms=4, color=COLORS[method], label=f"{method} ({lab})")
        if method.startswith("ours"):
            y = [max(r["estimated_error"], 1e-5) * 100 for r in mr]
            ax.plot(t, y, "x", ms=7, color=COLORS[method], label=f"{method}: final estimated error")
            last = res.get("series", {}).get(f"{method} eps={mr[-1]['param']}") if mr else None
            if last:
                ax.plot([p[0] for p in last], [max(p[1], 1e-5) * 100 for p in last], ":", lw=1,
                        color=COLORS[method], label=f"{method}: estimate per iteration (eps={mr[-1]['param']:g})")
        else:
            for r in mr:
                ax.annotate(f"{r['param']}", (r["seconds"], max(r["err_all"], 1e-5) * 100), fontsize=7,
                            textcoords="offset points", xytext=(3, 3), color=COLORS[method])
    for tgt in TARGETS:
        ax.axhline(tgt * 100, color="0.85", lw=0.8, zorder=0)
    if info["noise_all"] > 0:
        ax.axhline(info["noise_all"] * 100, color="0.5", ls=":", lw=1, label="reference noise (all)")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("wall time of the bake [s]")
    ax.set_ylabel("relative RMS error [%] (shown >= 0.001 %)")
    ax.set_title(f"{info['scene']}: {info['title']}", fontsize=9)
    ax.grid(True, which="both", alpha=0.25)
    ax.legend(fontsize=6.5, loc="center left", bbox_to_anchor=(1.01, 0.5))
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def write_csv(results, path):
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=CSV_FIELDS, extrasaction="ignore")
        w.writeheader()
        for res in results:
            for r in res.get("rows", []):
                w.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in r.items()})


def machine():
    model = "unknown"
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    model = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    load = os.getloadavg() if hasattr(os, "getloadavg") else (0, 0, 0)
    return {"nproc": os.cpu_count(), "cpu": model, "python": platform.python_version(),
            "load_at_start": [round(x, 2) for x in load]}


def cpu_ticks():
    """(steal, total) clock ticks of all CPUs since boot from /proc/stat, or None: the share the
    hypervisor stole over a run is how far its timings can be trusted (on 2026-12-21 up to 45 %
    during the Cornell sweep nearly doubled our bake's time and not the path tracer's)."""
    try:
        with open("/proc/stat") as f:
            ticks = [int(x) for x in f.readline().split()[1:]]
    except (OSError, ValueError):
        return None
    return (ticks[7] if len(ticks) > 7 else 0), sum(ticks[:8])


def stolen_share(start, now) -> str:
    if start is None or now is None or now[1] <= start[1]:
        return "unknown"
    return f"{100.0 * (now[0] - start[0]) / (now[1] - start[1]):.1f} %"


def update_docs(md_path, block):
    begin, end = "<!-- bench:begin -->", "<!-- bench:end -->"
    text = open(md_path).read() if os.path.exists(md_path) else f"# Benchmarks\n\n{begin}\n{end}\n"
    if begin not in text or end not in text:
        text += f"\n{begin}\n{end}\n"
    a, b = text.index(begin) + len(begin), text.index(end)
    with open(md_path, "w") as f:
        f.write(text[:a] + "\n" + block + text[b:])


# --------------------------------------------------------------------------- driver


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="smoke run: small scenes, one threshold, 4 and 16 spp")
    ap.add_argument("--scenes", default="", help="comma-separated scene names (default: all; --quick: 3 small)")
    ap.add_argument("--budget", type=float, default=0.0, help="seconds per method per scene (default 75, quick 20)")
    ap.add_argument("--scene-budget", default="", help="per-scene budgets, e.g. cornell=300,two_rooms=120 "
                    "(default: cornell=%g unless --quick)" % CORNELL_BUDGET)
    ap.add_argument("--thresholds", default="", help="comma-separated error thresholds for our bake")
    ap.add_argument("--samples", default="", help="comma-separated Cycles sample counts")
    ap.add_argument("--out", default="", help="output directory (default out/benchmarks; --docs: docs/benchmarks)")
    ap.add_argument("--docs", action="store_true", help="write into docs/benchmarks/ and docs/benchmarks.md")
    ap.add_argument("--timeout", type=float, default=0.0,
                    help="seconds before a scene's worker is stopped (default 4 x its budget + 180)")
    ap.add_argument("--repeats", type=int, default=0,
                    help=f"timed runs of each bake under {REPEAT_UNDER:g} s, the median counts "
                         f"(default {REPEATS}, quick 1)")
    ap.add_argument("--worker", help=argparse.SUPPRESS)
    ap.add_argument("--json", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    import bench_scenes

    thresholds = [float(x) for x in args.thresholds.split(",") if x] or ([0.04] if args.quick else THRESHOLDS)
    samples = [int(x) for x in args.samples.split(",") if x] or ([4, 16] if args.quick else SAMPLES)
    budget = args.budget or (20.0 if args.quick else 75.0)
    repeats = max(1, args.repeats or (1 if args.quick else REPEATS))
    budgets = {} if args.quick else {"cornell": max(budget, CORNELL_BUDGET)}
    for item in filter(None, args.scene_budget.split(",")):
        k, v = item.split("=")
        budgets[k.strip()] = float(v)

    if args.worker:
        def log(msg):
            print(msg, flush=True)
        def checkpoint(res):
            with open(args.json + ".tmp", "w") as f:
                json.dump(res, f)
            os.replace(args.json + ".tmp", args.json)

        try:
            res = run_scene(args.worker, thresholds, samples, budget, log, checkpoint, repeats)
        except Exception:  # noqa: BLE001
            res = {"scene": args.worker, "failure": traceback.format_exc(limit=3).strip().splitlines()[-1],
                   "traceback": traceback.format_exc()}
            print(res["traceback"], file=sys.stderr, flush=True)
        with open(args.json, "w") as f:
            json.dump(res, f)
        return 0

    names = [n for n in args.scenes.split(",") if n] or (QUICK_SCENES if args.quick else list(bench_scenes.SCENES))
    unknown = [n for n in names if n not in bench_scenes.SCENES]
    if unknown:
        ap.error(f"unknown scenes {unknown}; known: {list(bench_scenes.SCENES)}")
    out = os.path.abspath(args.out or (os.path.join(ROOT, "docs", "benchmarks") if args.docs
                                       else os.path.join(ROOT, "out", "benchmarks")))
    side = os.path.join(ROOT, "out", "benchmarks") if args.docs else out  # tables.md, run.json (not committed)
    os.makedirs(out, exist_ok=True)
    os.makedirs(side, exist_ok=True)
    timeout = args.timeout
    started = time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())
    mach = machine()
    ticks_at_start = cpu_ticks()
    print(f"bench: {len(names)} scenes, budget {budget:g} s per method, thresholds {thresholds}, spp {samples}; "
          f"{mach['nproc']} x {mach['cpu']}, load {mach['load_at_start']}", flush=True)
    results = []
    t_all = time.perf_counter()

    def emit(results, names, final):
        """CSV, plots, tables (and docs) for the scenes done so far: a run stopped early keeps them."""
        total = time.perf_counter() - t_all
        finished = time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())
        write_csv(results, os.path.join(out, "results.csv"))
        res = results[-1]
        if res.get("rows"):
            try:
                plot(res, os.path.join(out, f"{res['info']['scene']}.png"))
            except Exception as exc:  # noqa: BLE001
                print(f"bench: plot for {res['info']['scene']} failed: {exc}", flush=True)
        done = "" if final else f" (partial: {len(results)} of {len(names)} scenes)"
        head = (f"Run {started} – {finished} ({total / 60:.1f} min){done}, {mach['nproc']} cores, {mach['cpu']}, "
                f"Python {mach['python']}, load average at start {mach['load_at_start']}, "
                f"CPU time stolen by the host {stolen_share(ticks_at_start, cpu_ticks())}; "
                f"budget {budget:g} s per method per scene "
                f"({', '.join(f'{k} {v:g} s' for k, v in budgets.items()) or 'no exceptions'}); "
                f"our thresholds {thresholds}; Cycles spp {samples}; each run under {REPEAT_UNDER:g} s timed "
                f"{repeats} times, the median shown (the methods taking turns).\n\n")
        block = head + tables(results)
        with open(os.path.join(side, "tables.md"), "w") as f:
            f.write(block.replace("](benchmarks/", f"]({os.path.relpath(out, side)}/"))
        with open(os.path.join(side, "run.json"), "w") as f:
            json.dump({"machine": mach, "started": started, "finished": finished, "results": results}, f,
                      default=str)
        if args.docs:
            update_docs(os.path.join(ROOT, "docs", "benchmarks.md"), block)
        if final:
            print(f"bench: wrote {os.path.relpath(out, ROOT)}/results.csv, *.png, "
                  f"{os.path.relpath(side, ROOT)}/tables.md in {total:.0f} s", flush=True)
        return block

    for name in names:
        fd, jpath = tempfile.mkstemp(prefix=f"bench-{name}-", suffix=".json")
        os.close(fd)
        b = budgets.get(name, budget)
        # 3 sweeps of ~b each, one overshoot, set-up, and at most every run repeated
        deadline_s = timeout or (4 * b + 180 + (repeats - 1) * REPEAT_UNDER * (2 * len(thresholds) + len(samples)))
        cmd = [sys.executable, os.path.abspath(__file__), "--worker", name, "--json", jpath, "--budget", str(b),
               "--thresholds", ",".join(map(str, thresholds)), "--samples", ",".join(map(str, samples)),
               "--repeats", str(repeats)]
        t0 = time.perf_counter()
        proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        watchdog = threading.Timer(deadline_s, proc.kill)  # a hanging worker is stopped, the run goes on
        watchdog.start()
        tail = []
        try:
            for line in proc.stdout:
                line = line.rstrip()
                if line.startswith(("Fra:", "Info:")) or "| Baking" in line:
                    continue
                tail = (tail + [line])[-20:]
                print("  " + line, flush=True)
            proc.wait()
        finally:
            watchdog.cancel()
        if proc.returncode and proc.returncode < 0:
            tail.append(f"stopped after {deadline_s:.0f} s (signal {-proc.returncode})")
        res = None
        try:
            with open(jpath) as f:
                res = json.load(f)
        except (OSError, ValueError):
            pass
        finally:
            for p in (jpath, jpath + ".tmp"):
                if os.path.exists(p):
                    os.unlink(p)
        if res is not None and res.pop("partial", False):
            res["errors"].append("worker stopped before the end of its sweep: " + " / ".join(tail[-3:]))
        if res is None:
            res = {"scene": name, "failure": f"worker exited with {proc.returncode} after "
                                             f"{time.perf_counter() - t0:.0f} s: " + " / ".join(tail[-3:])}
        if "failure" in res:
            print(f"bench: {name} FAILED: {res['failure']}", flush=True)
        else:
            res["info"]["budget"] = b
            res["info"]["wall"] = time.perf_counter() - t0
            res["info"]["load_after"] = [round(x, 2) for x in os.getloadavg()]
        results.append(res)
        emit(results, names, final=False)
    block = emit(results, names, final=True)
    print(block, flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
