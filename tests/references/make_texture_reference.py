"""Cycles image-bake reference of the Cornell box lightmaps (run with the bpy venv python).

    python tests/references/make_texture_reference.py                 # 1024 spp seed 11 + 256 spp seed 12
    python tests/references/make_texture_reference.py --samples 16 --noise-samples 8 --out /tmp/t.npz

The Cornell box of tests/scenes/cornell.py with the lightmap UVs of tests/scenes/cornell_uv.py
(walls fill the unit square; each block is a 3 x 2 atlas of its faces), every object but the
light baked by Cycles into its own SIZE x SIZE float image (COMBINED: emission + direct +
indirect, margin 0), with adaptive sampling and denoising off, clamps off and 64 bounces
(tests/scenes/cornell_bpy.configure_cycles_reference). Two bakes with different seeds: the
reference (``--samples``, ``--seed``) and a noise probe (``--noise-samples``, ``--noise-seed``).
Cycles' per-texel noise falls as 1/sqrt(samples), so the two give the reference's own noise:
rms(a - b)^2 = s_ref^2 (1 + samples / noise_samples). A 16k-sample image bake of 7 x 256^2
texels would take about 7 hours on this machine (~2e5 samples/s on 2 cores), hence the
default of 1024 samples and the stated noise.

Stores: object_names (K,), size, for each object ``<name>_combined`` (H, W, 3) and
``<name>_noise`` (H, W, 3) float32 (row y = image row from the bottom, as bpy pixels),
``<name>_mask`` (H, W) bool (texels Cycles baked), ``<name>_uv`` (L, 2) the corner UVs used;
params (JSON string: samples, seeds, seconds, settings, measured noise).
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

import bpy  # noqa: E402

from tests.scenes import cornell, cornell_uv  # noqa: E402
from tests.scenes.cornell_bpy import build_cornell, configure_cycles_reference  # noqa: E402

DEFAULT_OUT = os.path.join(ROOT, "tests", "data", "texture", "cornell_texture_256.npz")
BAKED = [n for n in cornell.OBJECT_NAMES if n != "light"]
EMPTY = -1.0  # initial red channel of every texel: whatever Cycles did not bake keeps it


def setup(size):
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    objs = build_cornell(scene)
    uvs = cornell_uv.apply({n: objs[n] for n in BAKED}, cornell.GRID)
    images = {}
    for n in BAKED:
        ob = objs[n]
        mat = ob.data.materials[0].copy()  # one material per object: each bakes into its own image
        mat.name = f"{n} bake"
        ob.data.materials[0] = mat
        img = bpy.data.images.new(f"{n}_ref", size, size, alpha=True, float_buffer=True)
        node = mat.node_tree.nodes.new("ShaderNodeTexImage")
        node.image = img
        mat.node_tree.nodes.active = node
        images[n] = img
    return scene, objs, uvs, images


def bake(scene, objs, images, samples, seed, size):
    configure_cycles_reference(scene, samples, seed)
    init = np.zeros((size, size, 4), np.float32)
    init[..., 0] = EMPTY
    for img in images.values():
        img.pixels.foreach_set(init.ravel())
    view_layer = bpy.context.view_layer
    for ob in view_layer.objects:
        ob.select_set(ob.name in BAKED)
    view_layer.objects.active = objs[BAKED[0]]
    b = scene.render.bake
    b.target = "IMAGE_TEXTURES"
    b.margin = 0
    b.use_clear = False
    b.use_pass_direct = b.use_pass_indirect = True
    b.use_pass_color = False
    b.use_pass_diffuse = b.use_pass_glossy = b.use_pass_transmission = b.use_pass_emit = True
    t0 = time.time()
    bpy.ops.object.bake(type="COMBINED", target="IMAGE_TEXTURES", margin=0, use_clear=False)
    dt = time.time() - t0
    out = {}
    for n, img in images.items():
        px = np.empty(size * size * 4, np.float32)
        img.pixels.foreach_get(px)
        px = px.reshape(size, size, 4)
        out[n] = (px[..., :3].copy(), px[..., 0] != EMPTY)
    return out, dt


def rel_rms(a, b, mask):
    m = mask[..., None] & (b > 1e-6)
    m = np.broadcast_to(m, a.shape)
    return float(np.sqrt(np.mean(((a[m] - b[m]) / b[m]) ** 2)))


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--size", type=int, default=256)
    ap.add_argument("--samples", type=int, default=1024)
    ap.add_argument("--seed", type=int, default=11)
    ap.add_argument("--noise-samples", type=int, default=256)
    ap.add_argument("--noise-seed", type=int, default=12)
    ap.add_argument("--out", default=DEFAULT_OUT)
    args = ap.parse_args(argv)

    scene, objs, uvs, images = setup(args.size)
    ref, t_ref = bake(scene, objs, images, args.samples, args.seed, args.size)
    print(f"reference: {args.samples} spp, seed {args.seed}: {t_ref:.1f} s", flush=True)
    probe, t_probe = bake(scene, objs, images, args.noise_samples, args.noise_seed, args.size)
    print(f"noise probe: {args.noise_samples} spp, seed {args.noise_seed}: {t_probe:.1f} s", flush=True)

    data = {"object_names": np.array(BAKED), "size": np.array(args.size)}
    noise = {}
    scale = 1.0 + args.samples / args.noise_samples
    for n in BAKED:
        (a, ma), (b, mb) = ref[n], probe[n]
        mask = ma & mb
        diff = rel_rms(b, a, mask)
        noise[n] = {"texels": int(mask.sum()), "rel_rms_probe_vs_ref": diff,
                    "reference_noise": diff / np.sqrt(scale), "mask_mismatch": int((ma != mb).sum())}
        data[f"{n}_combined"] = a.astype(np.float32)
        data[f"{n}_noise"] = b.astype(np.float32)
        data[f"{n}_mask"] = mask
        data[f"{n}_uv"] = uvs[n].astype(np.float32)
        print(f"{n:12s} texels {mask.sum():6d}  probe vs ref {diff * 100:.2f} %  "
              f"-> reference noise {noise[n]['reference_noise'] * 100:.2f} %", flush=True)
    params = {
        "size": args.size, "samples": args.samples, "seed": args.seed, "noise_samples": args.noise_samples,
        "noise_seed": args.noise_seed, "seconds": t_ref, "noise_seconds": t_probe,
        "blender": bpy.app.version_string, "clamp": 0, "bounces": 64, "adaptive": False, "denoise": False,
        "bake": "COMBINED, IMAGE_TEXTURES, margin 0", "noise": noise,
    }
    data["params"] = np.array(json.dumps(params))
    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    np.savez_compressed(args.out, **data)
    print("wrote", args.out, os.path.getsize(args.out), "bytes", flush=True)


if __name__ == "__main__":
    main(sys.argv[1:])
