"""Cycles image-bake reference of the Cornell box lightmaps (run with the bpy venv python).

    python tests/references/make_texture_reference.py                 # 2 x 128 spp, seeds 11 and 12
    python tests/references/make_texture_reference.py --samples 16 --out /tmp/t.npz

The Cornell box of tests/scenes/cornell.py with the lightmap UVs of tests/scenes/cornell_uv.py
(walls fill the unit square; each block is a 3 x 2 atlas of its faces), every object but the
light baked by Cycles into its own SIZE x SIZE float image (COMBINED: emission + direct +
indirect, margin 0), with adaptive sampling and denoising off, clamps off and 64 bounces
(tests/scenes/cornell_bpy.configure_cycles_reference). Two bakes of ``--samples`` each with
different seeds (``--seed``, ``--seed2``): the reference is their mean, and half their
difference has the same per-texel noise as that mean, so the reference states its own noise.
A 16k-sample image bake of its 424 548 covered texels would take about 10 hours of both cores here
(~2e5 samples/s), and the cores are shared; hence the default of 2 x 128 samples.

Stores: object_names (K,), size, for each object ``<name>_combined`` (H, W, 3) the mean and
``<name>_noise`` (H, W, 3) half the difference, float16 (row y = image row from the bottom, as
bpy pixels), ``<name>_mask`` (H, W) bool (texels both bakes wrote), ``<name>_uv`` (L, 2) the
corner UVs used; params (JSON string: samples, seeds, seconds, settings, measured noise).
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
    ap.add_argument("--samples", type=int, default=128, help="per bake; the reference has twice as many")
    ap.add_argument("--seed", type=int, default=11)
    ap.add_argument("--seed2", type=int, default=12)
    ap.add_argument("--out", default=DEFAULT_OUT)
    args = ap.parse_args(argv)

    scene, objs, uvs, images = setup(args.size)
    first, t1 = bake(scene, objs, images, args.samples, args.seed, args.size)
    print(f"bake 1: {args.samples} spp, seed {args.seed}: {t1:.1f} s", flush=True)
    second, t2 = bake(scene, objs, images, args.samples, args.seed2, args.size)
    print(f"bake 2: {args.samples} spp, seed {args.seed2}: {t2:.1f} s", flush=True)

    data = {"object_names": np.array(BAKED), "size": np.array(args.size)}
    noise = {}
    for n in BAKED:
        (a, ma), (b, mb) = first[n], second[n]
        mask = ma & mb
        mean, half = 0.5 * (a + b), 0.5 * (a - b)
        sig = rel_rms(mean + half, mean, mask & (mean.mean(axis=2) > 0.05 * mean.mean(axis=2)[mask].mean()))
        noise[n] = {"texels": int(mask.sum()), "reference_noise": sig, "mask_mismatch": int((ma != mb).sum())}
        data[f"{n}_combined"] = mean.astype(np.float16)  # 5e-4 precision, far below the texel noise
        data[f"{n}_noise"] = half.astype(np.float16)
        data[f"{n}_mask"] = mask
        data[f"{n}_uv"] = uvs[n].astype(np.float32)
        print(f"{n:12s} texels {mask.sum():6d}  reference noise {sig * 100:.2f} % "
              f"(relative RMS over texels brighter than 5 % of the mean)", flush=True)
    params = {
        "size": args.size, "samples": 2 * args.samples, "samples_per_bake": args.samples,
        "seeds": [args.seed, args.seed2], "seconds": [t1, t2],
        "blender": bpy.app.version_string, "clamp": 0, "bounces": 64, "adaptive": False, "denoise": False,
        "bake": "COMBINED, IMAGE_TEXTURES, margin 0", "noise": noise,
    }
    data["params"] = np.array(json.dumps(params))
    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    np.savez_compressed(args.out, **data)
    print("wrote", args.out, os.path.getsize(args.out), "bytes", flush=True)


if __name__ == "__main__":
    main(sys.argv[1:])
