"""Scaling of our bake: wall time and peak memory against the triangle count (issue 5, optional part).

    .venv/bin/python tests/benchmarks/bench_scaling.py                       # n = 4, 6, 9, 13, 16 cuts per face
    .venv/bin/python tests/benchmarks/bench_scaling.py --cuts 4,8 --csv out/benchmarks/scaling.csv

Scene: a closed 1 m box, every face cut into n x n quads (12 n^2 triangles), rho = 0.7, a 0.2 m
emitter under the ceiling (2 triangles), bake points at every face corner, importance off,
error threshold 0.1, refinement time limit 60 s. Each size runs in a fresh subprocess, so the peak
resident set (``ru_maxrss``) is that bake's (it includes ~the interpreter + numpy + embree baseline,
measured with n = 0: no bake). The exponent is the least-squares slope of log(time) on log(triangles)
over the sizes given.  Triangle counts stay <= ~3k: the solver links input faces O(k^2) for now.
"""
from __future__ import annotations

import argparse
import csv
import json
import os
import subprocess
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))
sys.path.insert(0, ROOT)
sys.path.insert(0, HERE)


def box_scene(n):
    import bench_scenes as bsc

    parts = bsc.box_faces((0, 0, 0), (1, 1, 1), 1.0 / n)
    room = bsc.obj("box", parts, (0.7, 0.7, 0.7))
    q = np.array([(0.4, 0.4, 0.99), (0.6, 0.4, 0.99), (0.6, 0.6, 0.99), (0.4, 0.6, 0.99)])
    light = bsc.obj("light", (q[::-1].copy(), np.array([[0, 1, 2, 3]])), (0, 0, 0), (20.0, 20.0, 20.0))
    return bsc.BenchScene(f"box{n}", f"box {n}x{n}", [room, light], bsc.make_camera((0.5, 0.05, 0.5), (0.5, 1, 0.5)))


def child(n):
    import resource

    out = {"cuts": n}
    if n > 0:
        import bench_scenes as bsc
        from solver import Settings, bake

        bs = box_scene(n)
        scene, pts, _, _ = bsc.to_solver(bs)
        t0 = time.perf_counter()
        r = bake(scene, pts, Settings(use_importance=False, error_threshold=0.02, time_limit=60.0))
        out.update(seconds=time.perf_counter() - t0, triangles=len(scene.triangles), points=len(pts.positions),
                   stages=r.report["stages"], elements=r.report["totals"]["elements"],
                   links=r.report["totals"]["links"], stop=r.report["stop_reason"])
    else:
        import solver  # noqa: F401  (the import baseline)
    out["peak_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    print(json.dumps(out), flush=True)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cuts", default="4,6,9,13,16")
    ap.add_argument("--csv", default=os.path.join(ROOT, "out", "benchmarks", "scaling.csv"))
    ap.add_argument("--png", default="", help="also plot time and memory vs triangles to this file")
    ap.add_argument("--plot-only", action="store_true", help="plot --csv to --png without baking")
    ap.add_argument("--child", type=int, default=None, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child is not None:
        return child(args.child)
    if args.plot_only:
        return plot(args.csv, args.png)
    rows = []
    for n in [0] + [int(c) for c in args.cuts.split(",")]:
        p = subprocess.run([sys.executable, os.path.abspath(__file__), "--child", str(n)], cwd=ROOT,
                           capture_output=True, text=True)
        try:
            row = json.loads(p.stdout.strip().splitlines()[-1])
        except (IndexError, ValueError):
            print(f"scaling: n={n} failed: {p.stderr.strip().splitlines()[-1:]}", flush=True)
            continue
        rows.append(row)
        if n:
            st = ", ".join(f"{k} {v:.1f} s" for k, v in row["stages"].items())
            print(f"scaling: {row['triangles']:5d} triangles {row['seconds']:7.1f} s  peak {row['peak_rss_mb']:6.0f} MB  "
                  f"({st}; {row['elements']} elements, {row['links']} links, {row['stop']})", flush=True)
        else:
            print(f"scaling: baseline (imports only) peak {row['peak_rss_mb']:.0f} MB", flush=True)
    bake_rows = [r for r in rows if r["cuts"] > 0]
    if len(bake_rows) >= 2:
        t = np.array([r["triangles"] for r in bake_rows], float)
        for key in ("seconds", "peak_rss_mb"):
            y = np.array([r[key] for r in bake_rows], float)
            if key == "peak_rss_mb":
                y = np.maximum(y - rows[0]["peak_rss_mb"], 1.0) if rows[0]["cuts"] == 0 else y
            slope = np.polyfit(np.log(t), np.log(y), 1)[0]
            print(f"scaling: {key}{' above baseline' if key == 'peak_rss_mb' else ''} ~ triangles^{slope:.2f}")
    os.makedirs(os.path.dirname(os.path.abspath(args.csv)), exist_ok=True)
    with open(args.csv, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["triangles", "seconds", "peak_rss_mb", "elements", "links", "stop_reason", "stages"])
        for r in bake_rows:
            w.writerow([r["triangles"], f"{r['seconds']:.3f}", f"{r['peak_rss_mb']:.1f}", r["elements"], r["links"],
                        r["stop"], json.dumps(r["stages"])])
        if rows and rows[0]["cuts"] == 0:
            w.writerow([0, "", f"{rows[0]['peak_rss_mb']:.1f}", "", "", "baseline (imports only)", ""])
    print(f"scaling: wrote {os.path.relpath(args.csv, ROOT)}")
    if args.png:
        plot(args.csv, args.png)
    return 0


def plot(csv_path, png_path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    with open(csv_path) as f:
        rows = list(csv.DictReader(f))
    base = [float(r["peak_rss_mb"]) for r in rows if r["triangles"] == "0"]
    rows = [r for r in rows if r["triangles"] != "0"]
    t = np.array([float(r["triangles"]) for r in rows])
    sec = np.array([float(r["seconds"]) for r in rows])
    mem = np.array([float(r["peak_rss_mb"]) for r in rows])
    link = np.array([json.loads(r["stages"]).get("link", np.nan) for r in rows])
    fig, ax = plt.subplots(1, 2, figsize=(9, 3.6), dpi=100)
    k = np.polyfit(np.log(t), np.log(sec), 1)[0]
    ax[0].loglog(t, sec, "o-", label=f"whole bake (~T^{k:.2f})")
    kl = np.polyfit(np.log(t), np.log(link), 1)[0]
    ax[0].loglog(t, link, "s--", label=f"linking stage (~T^{kl:.2f})")
    ax[0].set_xlabel("triangles")
    ax[0].set_ylabel("wall time [s]")
    ax[0].legend(fontsize=8)
    ax[0].grid(True, which="both", alpha=0.3)
    above = mem - (base[0] if base else 0.0)
    km = np.polyfit(np.log(t), np.log(np.maximum(above, 1.0)), 1)[0]
    ax[1].loglog(t, mem, "o-", label=f"peak RSS (above baseline ~T^{km:.2f})")
    if base:
        ax[1].axhline(base[0], color="0.5", ls=":", label=f"baseline (imports) {base[0]:.0f} MB")
    ax[1].set_xlabel("triangles")
    ax[1].set_ylabel("peak resident memory [MB]")
    ax[1].legend(fontsize=8)
    ax[1].grid(True, which="both", alpha=0.3)
    from matplotlib.ticker import NullFormatter

    for a in ax:
        a.xaxis.set_minor_formatter(NullFormatter())
        a.yaxis.set_minor_formatter(NullFormatter())
    fig.suptitle("our bake, closed box, threshold 0.1, importance off", fontsize=9)
    fig.tight_layout()
    fig.savefig(png_path)
    plt.close(fig)
    print(f"scaling: wrote {png_path}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
