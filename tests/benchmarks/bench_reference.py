"""High-sample Cycles references for the benchmark scenes without an analytic solution.

    .venv/bin/python tests/benchmarks/bench_reference.py                  # all missing references
    .venv/bin/python tests/benchmarks/bench_reference.py --scenes courtyard --samples 8192 --force
    .venv/bin/python tests/benchmarks/bench_reference.py --cache          # write under tests/.cache instead

A reference is two independent Cycles bakes of ``samples / 2`` spp each, seeds 11 and 12 (the sweep
bakes use seed 1, so the reference does not share their samples), stored per vertex as ``a`` and
``b`` (float32); the reference value is their mean and ``(a - b) / 2`` estimates its noise, so the
report can state how far down an error can be measured.  Files: ``tests/data/benchmarks/<scene>.npz``
(committed, a few tens of KB) or ``tests/.cache/benchmarks/<scene>.npz``.  The Cornell box has its
pair too (2026-12-24): its old single 16k bake (``tests/data/cornell_combined_16k.npz``, seed 7, still
the solver tests' reference) carried one noise figure, 0.2 % rel-L2 over all vertices, which the
ceiling over the lamp dominates; in view its noise is larger, and the benchmark took it for error.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))
sys.path.insert(0, ROOT)
sys.path.insert(0, HERE)

import bench_scenes  # noqa: E402

DATA_DIR = os.path.join(ROOT, "tests", "data", "benchmarks")
CACHE_DIR = os.path.join(ROOT, "tests", ".cache", "benchmarks")
SEEDS = (11, 12)
# two rooms and white room at 64k (2026-12-24): at 16k their in-view noise (0.82 / 1.04 %) was
# above the errors being measured (0.3-0.9 %); 4x the samples halves it. The two rooms at 128k
# since 18:01 that day (in view 0.41 -> 0.30 %: the importance gain is read near 0.5 %)
DEFAULT_SAMPLES = {"courtyard": 16384, "two_rooms": 131072, "white_room": 65536, "cornell": 65536}


class Reference:
    def __init__(self, values, kind, noise=None, noise_rel=None, params=None):
        self.values = values  # (N, 3) per vertex
        self.kind = kind  # text for the report
        self.noise = noise  # (N, 3) per-vertex noise estimate (one sigma) or None
        self.noise_rel = noise_rel  # scalar relative noise (used when noise is None)
        self.params = params or {}

    def noise_rel_rms(self, mask):
        """Relative RMS noise of the reference over mask (the floor under any measured error)."""
        if self.noise is not None:
            r = self.values[mask]
            return float(np.sqrt(np.mean(self.noise[mask] ** 2)) / max(np.sqrt(np.mean(r ** 2)), 1e-300))
        return float(self.noise_rel or 0.0)


def path_for(name, cache=False):
    return os.path.join(CACHE_DIR if cache else DATA_DIR, f"{name}.npz")


def find(name):
    for p in (path_for(name), path_for(name, cache=True)):
        if os.path.exists(p):
            return p
    return None


def load(bs) -> Reference | None:
    """The reference for a scene: analytic or a stored Cycles pair; None if missing."""
    if bs.analytic is not None:
        return Reference(np.asarray(bs.analytic(bs), float), "analytic", noise_rel=0.0)
    path = find(bs.name)
    if path is None:
        return None
    d = np.load(path)
    p = json.loads(str(d["params"]))
    a, b = np.asarray(d["a"], float), np.asarray(d["b"], float)
    pos, _, _, _ = bench_scenes.vertex_table(bs)
    if a.shape != (len(pos), 3):
        raise ValueError(f"{path}: reference has {a.shape[0]} rows, scene has {len(pos)} vertices: regenerate it")
    return Reference(0.5 * (a + b), f"Cycles {p['samples']} spp (seeds {p['seeds'][0]}+{p['seeds'][1]})",
                     noise=0.5 * np.abs(a - b), params=p)


def make(bs, samples, cache=False, log=print):
    from bench_cycles import CyclesBaker

    baker = CyclesBaker(bs)
    halves, secs = [], []
    for seed in SEEDS:
        v, dt = baker.bake(samples // 2, seed)
        halves.append(v.astype(np.float32))
        secs.append(dt)
        log(f"reference {bs.name}: {samples // 2} spp seed {seed}: {dt:.1f} s")
    params = {"samples": int(samples), "seeds": list(SEEDS), "seconds": secs, "quantity": bs.quantity,
              "bounces": bs.bounces, "made": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())}
    path = path_for(bs.name, cache)
    os.makedirs(os.path.dirname(path), exist_ok=True)
    np.savez_compressed(path, a=halves[0], b=halves[1], params=np.array(json.dumps(params)))
    log(f"wrote {os.path.relpath(path, ROOT)} ({os.path.getsize(path)} bytes)")
    return path


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenes", default="", help="comma-separated; default: every scene without analytic values")
    ap.add_argument("--samples", type=int, default=0, help="total spp (two halves); default per scene")
    ap.add_argument("--force", action="store_true", help="regenerate even if present")
    ap.add_argument("--cache", action="store_true", help="write under tests/.cache/benchmarks")
    args = ap.parse_args(argv)
    names = [n for n in args.scenes.split(",") if n] or list(bench_scenes.SCENES)
    for name in names:
        bs = bench_scenes.SCENES[name]()
        if bs.analytic is not None:
            continue
        if find(name) and not args.force:
            print(f"{name}: reference present ({os.path.relpath(find(name), ROOT)})")
            continue
        make(bs, args.samples or DEFAULT_SAMPLES.get(name, 8192), cache=args.cache)


if __name__ == "__main__":
    main(sys.argv[1:])
