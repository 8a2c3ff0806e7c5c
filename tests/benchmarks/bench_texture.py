"""Lightmap benchmark (issue 4): a 1024^2 lightmap of the Cornell box floor, our bake vs Cycles'
image bake at equal error. Run with the venv's python (make bench-texture):

    .venv/bin/python tests/benchmarks/bench_texture.py [--size 1024] [--error 0.01] [--cycles-samples 8 32]
        [--save bakes.npz | --load bakes.npz]     # keep the bakes / only measure stored ones

Both bake the floor of tests/scenes/cornell.py through the UVs of tests/scenes/cornell_uv.py (those
of the stored Cycles reference tests/data/texture/cornell_texture_256.npz, made by
tests/references/make_texture_reference.py),
COMBINED, margin 0. Errors are measured against that 256^2 reference on the floor's covered
texels brighter than 5 % of the mean, relative to our value, the reference's own noise
subtracted in quadrature:

* ours: the 1024^2 lightmap pooled down to 256^2 over the central 2 x 2 of each 4 x 4 block (the
  part of a 256^2 texel that its footprint, the central half texel as in Cycles, covers) against
  the reference;
* Cycles: unbiased, so its per-texel error at N samples is its noise, sigma(N) = sigma_ref *
  sqrt(N_ref / N) (checked here against a 1024^2 Cycles bake pooled the same way).

Equal error: the sample count N_eq where Cycles' per-texel noise equals our error, and the time
of a 1024^2 Cycles bake at N_eq from a straight-line fit t = a + b N over the sample counts run.
Prints a markdown table (docs/benchmarks.md, section "Lightmaps").
"""
from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import sys
import tempfile
import time

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path.insert(0, ROOT)
sys.path.insert(0, os.path.join(ROOT, "tools"))

import ext  # noqa: E402
from tests.scenes import cornell_uv  # noqa: E402

REF = os.path.join(ROOT, "tests", "data", "texture", "cornell_texture_256.npz")


def pool(img, k):
    """The k x k blocks of img averaged over their central k/2 x k/2 texels: the part of a texel of
    the k-times coarser reference that its footprint (the central half texel, as in Cycles' image
    bake) covers."""
    h, w = img.shape[:2]
    return img.reshape(h // k, k, w // k, k, -1)[:, k // 4:k - k // 4, :, k // 4:k - k // 4].mean(axis=(1, 3))


def rel_rms(ours, ref, noise, mask):
    return cornell_uv.lightmap_error(ours, ref, noise, mask)[:3]


def setup():
    import bpy

    from tests.scenes import cornell
    from tests.scenes.cornell_bpy import build_cornell

    bpy.ops.wm.read_factory_settings(use_empty=True)
    objs = build_cornell(bpy.context.scene)
    cornell_uv.apply({"floor": objs["floor"]}, cornell.GRID)
    for o in bpy.context.view_layer.objects:
        o.select_set(o == objs["floor"])
    bpy.context.view_layer.objects.active = objs["floor"]
    return objs


def pixels(img):
    w, h = img.size
    px = np.empty(w * h * 4, dtype=np.float32)
    img.pixels.foreach_get(px)
    return px.reshape(h, w, 4)


def ours(size, error):
    import addon_utils
    import bpy

    setup()
    addon_utils.enable(ext.ADDON_MODULE, default_set=True)
    s = bpy.context.scene.radiosity
    s.target, s.quantity, s.texture_size, s.texture_margin = "TEXTURE", "COMBINED", size, 0
    s.use_importance, s.error_threshold, s.selection = False, error, "SELECTED"
    t0 = time.perf_counter()
    assert bpy.ops.radiosity.bake() == {"FINISHED"}
    seconds = time.perf_counter() - t0
    rep = json.loads(s.last_report)
    return pixels(bpy.data.images["floor_Radiosity"]), seconds, rep


def cycles(size, samples, seed=5):
    import bpy

    from tests.scenes.cornell_bpy import configure_cycles_reference

    objs = setup()
    scene = bpy.context.scene
    configure_cycles_reference(scene, samples, seed)
    mat = objs["floor"].data.materials[0].copy()
    objs["floor"].data.materials[0] = mat
    img = bpy.data.images.new("cycles_floor", size, size, alpha=True, float_buffer=True)
    node = mat.node_tree.nodes.new("ShaderNodeTexImage")
    node.image = img
    mat.node_tree.nodes.active = node
    b = scene.render.bake
    b.use_pass_direct = b.use_pass_indirect = True
    b.use_pass_color = False
    b.use_pass_diffuse = b.use_pass_glossy = b.use_pass_transmission = b.use_pass_emit = True
    t0 = time.perf_counter()
    bpy.ops.object.bake(type="COMBINED", target="IMAGE_TEXTURES", margin=0, use_clear=True)
    return pixels(img), time.perf_counter() - t0


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--size", type=int, default=1024)
    ap.add_argument("--error", type=float, default=0.01, help="our error threshold")
    ap.add_argument("--cycles-samples", type=int, nargs="+", default=[8, 32])
    ap.add_argument("--save", help="keep the bakes (images, seconds) in this .npz")
    ap.add_argument("--load", help="measure the bakes stored by --save instead of baking")
    args = ap.parse_args(argv)
    bakes = dict(np.load(args.load, allow_pickle=False)) if args.load else run_bakes(args)
    if args.save:
        np.savez_compressed(args.save, **bakes)
    ref = np.load(REF)
    params = json.loads(str(ref["params"]))
    size = int(bakes["size"])
    k = size // int(ref["size"])
    mask = ref["floor_mask"]
    r, noise = ref["floor_combined"], ref["floor_noise"]
    t_ours = float(bakes["ours_seconds"])
    raw, sig, err = rel_rms(pool(bakes["ours"][..., :3], k), r, noise, mask)
    print(f"ours {size}^2: {t_ours:.1f} s, error {err * 100:.2f} % (raw {raw * 100:.2f} %, reference noise "
          f"{sig * 100:.2f} %), {str(bakes['ours_report'])}", flush=True)
    runs = []
    for n, t in zip(bakes["cycles_samples"], bakes["cycles_seconds"]):
        craw, _, _ = rel_rms(pool(bakes[f"cycles_{n}"][..., :3], k), r, noise, mask)
        pooled = (k - 2 * (k // 4)) ** 2
        predicted = math.sqrt(sig ** 2 * params["samples"] / (pooled * n) + sig ** 2)
        runs.append((int(n), float(t)))
        print(f"cycles {size}^2 at {n} spp: {t:.1f} s; pooled to {int(ref['size'])}^2 vs reference "
              f"{craw * 100:.2f} % (the noise model predicts {predicted * 100:.2f} %)", flush=True)
    ns, ts = np.array([x[0] for x in runs], float), np.array([x[1] for x in runs])
    slope, icpt = np.polyfit(ns, ts, 1) if len(ns) > 1 else (ts[0] / ns[0], 0.0)
    n_eq = params["samples"] * (sig / max(err, 1e-9)) ** 2
    t_eq = icpt + slope * n_eq
    print()
    print("| what | error vs Cycles ref. | seconds | ratio |")
    print("|---|---|---|---|")
    print(f"| ours, {size}² floor lightmap (error threshold {float(bakes['error'])}, importance off) | "
          f"{err * 100:.2f} % | {t_ours:.0f} | 1 |")
    for n, t in runs:
        e = sig * math.sqrt(params["samples"] / n)
        print(f"| Cycles image bake {size}², {n} spp (measured) | {e * 100:.1f} % per texel | {t:.0f} | "
              f"{t / t_ours:.2f} |")
    print(f"| Cycles image bake {size}² at equal error: {n_eq:.0f} spp (fit t = {icpt:.1f} + {slope:.3f} N) | "
          f"{err * 100:.2f} % per texel | {t_eq:.0f} | {t_eq / t_ours:.1f} |")


def run_bakes(args) -> dict:
    """Our bake and Cycles' at each sample count, in a sandboxed Blender user directory."""
    user = tempfile.mkdtemp(prefix="radiosity-bench-")
    os.environ.update({key: v for key, v in ext.sandbox_env(user).items() if key in ("HOME", "BLENDER_USER_RESOURCES")})
    import bpy

    dist = tempfile.mkdtemp(prefix="radiosity-dist-")
    out = {"size": np.array(args.size), "error": np.array(args.error),
           "cycles_samples": np.array(args.cycles_samples)}
    try:
        bpy.ops.extensions.package_install_files(filepath=ext.zip_for_platform(ext.build(dist)), repo="user_default",
                                                 enable_on_install=True)
        img, t, rep = ours(args.size, args.error)
        out.update(ours=img, ours_seconds=np.array(t), ours_report=np.array(json.dumps(rep.get("texture"))))
        print(f"ours {args.size}^2: {t:.1f} s {rep.get('texture')}", flush=True)
        secs = []
        for n in args.cycles_samples:
            cimg, t = cycles(args.size, n)
            out[f"cycles_{n}"] = cimg
            secs.append(t)
            print(f"cycles {args.size}^2 at {n} spp: {t:.1f} s", flush=True)
        out["cycles_seconds"] = np.array(secs)
    finally:
        shutil.rmtree(user, True)
        shutil.rmtree(dist, True)
    return out


if __name__ == "__main__":
    main(sys.argv[1:])
