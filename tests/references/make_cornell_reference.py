"""Cycles reference bake of the Cornell box (tests/scenes/cornell.py), run with the bpy venv python.

    python tests/references/make_cornell_reference.py                       # 16384 spp, seed 7
    python tests/references/make_cornell_reference.py --samples 256 --seed 1 --out /tmp/c256.npz

Bakes Cycles COMBINED (all passes: emission + direct + indirect) and DIFFUSE
(Direct + Indirect, no Color = irradiance / pi, "LIGHTING") to a FLOAT_COLOR
POINT-domain attribute on every object, light included, with adaptive
sampling and denoising off, clamps off, 64 bounces.  Stores one row per
vertex of every object (objects in cornell.OBJECT_NAMES order):

    positions (N,3) world, normals (N,3), combined (N,3), lighting (N,3),
    object_index (N,) int -> object_names[object_index], object_names (K,) str,
    params: JSON string (samples, seed, bake seconds, settings)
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

from tests.scenes import cornell  # noqa: E402
from tests.scenes.cornell_bpy import build_cornell, configure_cycles_reference  # noqa: E402

DEFAULT_OUT = os.path.join(ROOT, "tests", "data", "cornell_combined_16k.npz")


def bake(objects, bake_type, attr_name):
    scene = bpy.context.scene
    view_layer = bpy.context.view_layer
    for ob in objects:
        me = ob.data
        a = me.color_attributes.get(attr_name) or me.color_attributes.new(attr_name, "FLOAT_COLOR", "POINT")
        me.color_attributes.active_color = a
        me.attributes.active_color = a
    view_layer.update()
    for ob in view_layer.objects:
        ob.select_set(False)
    for ob in objects:
        ob.select_set(True)
    view_layer.objects.active = objects[0]
    b = scene.render.bake
    b.target = "VERTEX_COLORS"
    b.use_pass_direct = True
    b.use_pass_indirect = True
    b.use_pass_color = False
    b.use_pass_diffuse = b.use_pass_glossy = b.use_pass_transmission = b.use_pass_emit = True
    t0 = time.time()
    bpy.ops.object.bake(type=bake_type, target="VERTEX_COLORS")
    dt = time.time() - t0
    out = []
    for ob in objects:
        a = ob.data.color_attributes[attr_name]
        buf = np.empty(len(a.data) * 4, np.float32)
        a.data.foreach_get("color", buf)
        out.append(buf.reshape(-1, 4)[:, :3].copy())
    return out, dt


def vertex_data(ob):
    me = ob.data
    V = len(me.vertices)
    co = np.empty(V * 3)
    me.vertices.foreach_get("co", co)
    nrm = np.empty(V * 3)
    me.vertices.foreach_get("normal", nrm)
    M = np.array(ob.matrix_world)
    co = co.reshape(-1, 3) @ M[:3, :3].T + M[:3, 3]
    nrm = nrm.reshape(-1, 3) @ np.linalg.inv(M[:3, :3])
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    return co, nrm


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--samples", type=int, default=16384)
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--out", default=DEFAULT_OUT)
    ap.add_argument("--no-lighting", action="store_true", help="skip the DIFFUSE (lighting) bake")
    ap.add_argument("--compare", metavar="REF", help="after baking, print the deviation from this reference npz")
    args = ap.parse_args(argv)

    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    objs = build_cornell(scene)
    configure_cycles_reference(scene, args.samples, args.seed)
    names = list(cornell.OBJECT_NAMES)
    obs = [objs[n] for n in names]

    combined, t_comb = bake(obs, "COMBINED", "combined")
    print(f"COMBINED bake: {args.samples} spp, seed {args.seed}: {t_comb:.1f} s wall", flush=True)
    lighting, t_lit = None, 0.0
    if not args.no_lighting:
        lighting, t_lit = bake(obs, "DIFFUSE", "lighting")
        print(f"DIFFUSE (lighting) bake: {t_lit:.1f} s wall", flush=True)

    pos, nrm, idx = [], [], []
    for i, ob in enumerate(obs):
        p, n = vertex_data(ob)
        pos.append(p)
        nrm.append(n)
        idx.append(np.full(len(p), i, np.int32))
    params = {
        "samples": args.samples, "seed": args.seed, "combined_seconds": t_comb, "lighting_seconds": t_lit,
        "blender": bpy.app.version_string, "clamp": 0, "bounces": 64, "adaptive": False, "denoise": False,
        "light_sampling_threshold": 0.0, "domain": "POINT", "materials": "Principled, Specular IOR Level 0",
        "light_radiance": (cornell.LIGHT_COLOR * cornell.LIGHT_STRENGTH).tolist(),
        "combined": "COMBINED bake, all passes (outgoing radiance incl. emission)",
        "lighting": "DIFFUSE bake, Direct+Indirect, no Color (irradiance/pi)",
    }
    data = dict(positions=np.concatenate(pos).astype(np.float32), normals=np.concatenate(nrm).astype(np.float32),
                combined=np.concatenate(combined).astype(np.float32), object_index=np.concatenate(idx),
                object_names=np.array(names), params=np.array(json.dumps(params)))
    if lighting is not None:
        data["lighting"] = np.concatenate(lighting).astype(np.float32)
    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    np.savez_compressed(args.out, **data)
    print("wrote", args.out, os.path.getsize(args.out), "bytes", flush=True)
    if args.compare:
        for key in ("combined", "lighting"):
            if key in data:
                print(f"{key} vs {args.compare}: " + deviation_report(data, np.load(args.compare), key), flush=True)


def deviation_report(test, ref, key="combined"):
    """Relative RMS of ``test`` against ``ref`` over all vertices except the light (constant emission).

    rel_rms: sqrt(mean(((t - r) / r)^2)) over vertices and RGB channels with r > 1e-6;
    rel_l2: |t - r|_2 / |r|_2 (dominated by the bright ceiling spot over the light)."""
    names = [str(n) for n in ref["object_names"]]
    keep = ref["object_index"] != names.index("light")
    t = np.asarray(test[key], float)[keep]
    r = np.asarray(ref[key], float)[keep]
    m = r > 1e-6
    rel = (t[m] - r[m]) / r[m]
    return (f"rel_rms {np.sqrt(np.mean(rel ** 2)) * 100:.3f} %, mean {rel.mean() * 100:+.3f} %, "
            f"rel_l2 {np.linalg.norm(t - r) / np.linalg.norm(r) * 100:.3f} %, n {m.sum()}")


if __name__ == "__main__":
    main(sys.argv[1:])
