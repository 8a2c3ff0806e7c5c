"""Lightmap benchmark (issue 4): a 1024^2 lightmap of the Cornell box floor, our bake vs Cycles'
image bake at equal error. Run with the venv's python (make bench-texture):

    .venv/bin/python tests/benchmarks/bench_texture.py [--size 1024] [--error 0.05] [--cycles-samples 8 32]

Both bake the floor of tests/scenes/cornell.py through the UVs of the stored Cycles reference
(tests/data/texture/cornell_texture_256.npz, made by tests/references/make_texture_reference.py),
COMBINED, margin 0. Errors are measured against that 256^2 reference on the floor's covered
texels brighter than 5 % of the mean, relative to our value, the reference's own noise
subtracted in quadrature:

* ours: the 1024^2 lightmap box-averaged 4 x 4 down to 256^2 (a 256^2 texel's box is exactly the
  16 texels' boxes) against the reference;
* Cycles: unbiased, so its per-texel error at N samples is its noise, sigma(N) = sigma_ref *
  sqrt(N_ref / N) (checked here against a 1024^2 Cycles bake box-averaged the same way).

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
    h, w = img.shape[:2]
    return img.reshape(h // k, k, w // k, k, -1).mean(axis=(1, 3))


def rel_rms(ours, ref, noise, mask):
    return cornell_uv.lightmap_error(ours, ref, noise, mask)[:3]


def setup(ref):
    import bpy

    from tests.scenes.cornell_bpy import build_cornell

    bpy.ops.wm.read_factory_settings(use_empty=True)
    objs = build_cornell(bpy.context.scene)
    me = objs["floor"].data
    layer = me.uv_layers.new(name="UVMap")
    layer.data.foreach_set("uv", ref["floor_uv"].ravel())
    for o in bpy.context.view_layer.objects:
        o.select_set(o == objs["floor"])
    bpy.context.view_layer.objects.active = objs["floor"]
    return objs


def pixels(img):
    w, h = img.size
    px = np.empty(w * h * 4, dtype=np.float32)
    img.pixels.foreach_get(px)
    return px.reshape(h, w, 4)


def ours(ref, size, error):
    import addon_utils
    import bpy

    setup(ref)
    addon_utils.enable(ext.ADDON_MODULE, default_set=True)
    s = bpy.context.scene.radiosity
    s.target, s.quantity, s.texture_size, s.texture_margin = "TEXTURE", "COMBINED", size, 0
    s.use_importance, s.error_threshold, s.selection = False, error, "SELECTED"
    t0 = time.perf_counter()
    assert bpy.ops.radiosity.bake() == {"FINISHED"}
    seconds = time.perf_counter() - t0
    rep = json.loads(s.last_report)
    return pixels(bpy.data.images["floor_Radiosity"]), seconds, rep


def cycles(ref, size, samples, seed=5):
    import bpy

    from tests.scenes.cornell_bpy import configure_cycles_reference

    objs = setup(ref)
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
    ap.add_argument("--error", type=float, default=0.05, help="our error threshold")
    ap.add_argument("--cycles-samples", type=int, nargs="+", default=[8, 32])
    args = ap.parse_args(argv)
    ref = np.load(REF)
    params = json.loads(str(ref["params"]))
    k = args.size // int(ref["size"])
    mask = ref["floor_mask"]
    r, noise = ref["floor_combined"], ref["floor_noise"]

    user = tempfile.mkdtemp(prefix="radiosity-bench-")
    os.environ.update({key: v for key, v in ext.sandbox_env(user).items() if key in ("HOME", "BLENDER_USER_RESOURCES")})
    import bpy

    dist = tempfile.mkdtemp(prefix="radiosity-dist-")
    try:
        bpy.ops.extensions.package_install_files(filepath=ext.zip_for_platform(ext.build(dist)), repo="user_default",
                                                 enable_on_install=True)
        img, t_ours, rep = ours(ref, args.size, args.error)
        raw, sig, err = rel_rms(pool(img[..., :3], k), r, noise, mask)
        print(f"ours {args.size}^2: {t_ours:.1f} s, error {err * 100:.2f} % (raw {raw * 100:.2f} %, reference noise "
              f"{sig * 100:.2f} %), {rep.get('texture')}", flush=True)
        runs = []
        for n in args.cycles_samples:
            cimg, t = cycles(ref, args.size, n)
            craw, _, _ = rel_rms(pool(cimg[..., :3], k), r, noise, mask)
            # pooled k^2 texels = k^2 n samples a reference texel; its noise vs the model's
            predicted = math.sqrt(sig ** 2 * params["samples"] / (k * k * n) + sig ** 2)
            runs.append((n, t))
            print(f"cycles {args.size}^2 at {n} spp: {t:.1f} s; pooled vs reference {craw * 100:.2f} % "
                  f"(noise model predicts {predicted * 100:.2f} %)", flush=True)
    finally:
        shutil.rmtree(user, True)
        shutil.rmtree(dist, True)
    ns, ts = np.array([x[0] for x in runs], float), np.array([x[1] for x in runs])
    slope, icpt = np.polyfit(ns, ts, 1) if len(ns) > 1 else (ts[0] / ns[0], 0.0)
    n_eq = params["samples"] * (sig / max(err, 1e-9)) ** 2
    t_eq = icpt + slope * n_eq
    print()
    print("| what | error vs Cycles ref. | seconds | ratio |")
    print("|---|---|---|---|")
    print(f"| ours, {args.size}² floor lightmap (error threshold {args.error}, importance off) | "
          f"{err * 100:.2f} % | {t_ours:.0f} | 1 |")
    for n, t in runs:
        e = sig * math.sqrt(params["samples"] / n)
        print(f"| Cycles image bake {args.size}², {n} spp (measured) | {e * 100:.1f} % per texel | {t:.0f} | "
              f"{t / t_ours:.2f} |")
    print(f"| Cycles image bake {args.size}² at equal error: {n_eq:.0f} spp (fit t = {icpt:.1f} + {slope:.3f} N) | "
          f"{err * 100:.2f} % per texel | {t_eq:.0f} | {t_eq / t_ours:.1f} |")


if __name__ == "__main__":
    main(sys.argv[1:])
