"""``blender -b scene.blend -c radiosity_bake [options]``: a bake without a UI.

Exit status 0 on success; otherwise non-zero and one line on stderr saying why.
"""
import argparse
import math
import sys

import bpy


def parser():
    p = argparse.ArgumentParser(prog="blender -b FILE.blend -c radiosity_bake",
                                description="Bake radiosity into colour attributes.")
    p.add_argument("--target", choices=["vertex", "texture"], default=None)
    p.add_argument("--quantity", choices=["combined", "lighting"], default=None)
    p.add_argument("--no-importance", action="store_true", help="view-independent bake")
    p.add_argument("--gather-unseen", action="store_true",
                   help="with importance: also gather where no camera looks (default: element values there)")
    p.add_argument("--error", type=float, default=None, metavar="E", help="target relative error")
    p.add_argument("--time-limit", type=float, default=None, metavar="S", help="refinement seconds, 0 = none")
    p.add_argument("--max-elements", type=int, default=None)
    p.add_argument("--max-links", type=int, default=None)
    p.add_argument("--threads", type=int, default=None, metavar="N",
                   help="threads for ray casting and the solver's array work, 0 = all cores")
    p.add_argument("--selection", choices=["selected", "all"], default=None)
    p.add_argument("--attribute", default=None, help="colour attribute name (default: the scene setting)")
    p.add_argument("--domain", choices=["point", "corner"], default=None)
    p.add_argument("--size", "--texture-size", dest="texture_size", type=int, default=None, metavar="PX",
                   help="texture bakes: image size")
    p.add_argument("--margin", type=int, default=None, metavar="PX", help="texture bakes: margin texels")
    p.add_argument("--format", choices=["pack", "exr", "exr-half", "png"], default=None,
                   help="texture bakes: keep packed, or also save OpenEXR (float / half) or PNG (view transform)")
    p.add_argument("--outdir", default=None, metavar="DIR", help="texture bakes: folder for saved images")
    p.add_argument("--output-mesh", choices=["original", "refined"], default=None,
                   help="write onto the meshes, or make refined <name>_radiosity objects")
    p.add_argument("--face-budget", type=int, default=None, metavar="N", help="refined output: most faces")
    p.add_argument("--inspect", action="store_true",
                   help="refined output: write Radiosity Importance / Level / Error face attributes")
    p.add_argument("--hide-original", action="store_true", help="refined output: hide the originals in renders")
    p.add_argument("--overwrite", action="store_true", help="replace a same-name attribute we did not create")
    p.add_argument("--report", default=None, metavar="FILE", help="write the run report as JSON")
    p.add_argument("--output", default=None, metavar="OUT.blend", help="save the baked scene here")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    return p


def apply_args(props, args):
    if args.target:
        props.target = "TEXTURE" if args.target == "texture" else "VERTEX_COLORS"
    if args.quantity:
        props.quantity = args.quantity.upper()
    if args.no_importance:
        props.use_importance = False
    if args.gather_unseen:
        props.gather_unseen = True
    if args.error is not None:
        props.error_threshold = args.error
    if args.time_limit is not None:
        props.time_limit = args.time_limit
    if args.max_elements is not None:
        props.max_elements = args.max_elements
    if args.max_links is not None:
        props.max_links = args.max_links
    if args.threads is not None:
        props.threads = args.threads
    if args.selection:
        props.selection = args.selection.upper()
    if args.attribute:
        props.attribute_name = args.attribute
    if args.domain:
        props.domain = args.domain.upper()
    if args.texture_size is not None:
        props.texture_size = args.texture_size
        props.texture_size_mode = "FIXED"
    if args.margin is not None:
        props.texture_margin = args.margin
    if args.format:
        props.texture_output = {"pack": "PACK", "exr": "EXR_FULL", "exr-half": "EXR_HALF", "png": "PNG"}[args.format]
    if args.outdir is not None:
        props.texture_folder = args.outdir
    if args.overwrite:
        props.overwrite = True
    if args.output_mesh:
        props.output_mesh = args.output_mesh.upper()
    if args.face_budget is not None:
        props.face_budget = args.face_budget
    if args.inspect:
        props.use_inspection = True
    if args.hide_original:
        props.hide_original = True
    if args.report is not None:
        props.report_path = args.report


def invalid(args) -> str | None:
    """One line saying which numeric option is out of range, or None."""
    checks = [("--error", args.error, lambda x: 0 < x <= 1, "a number in (0, 1]"),
              ("--time-limit", args.time_limit, lambda x: x >= 0, "seconds >= 0 (0 = no limit)"),
              ("--max-elements", args.max_elements, lambda x: x >= 0, "a whole number >= 0 (0 = from memory)"),
              ("--max-links", args.max_links, lambda x: x >= 0, "a whole number >= 0 (0 = from memory)"),
              ("--threads", args.threads, lambda x: 0 <= x <= 1024, "a whole number in [0, 1024] (0 = all cores)"),
              ("--size/--texture-size", args.texture_size, lambda x: 8 <= x <= 8192, "pixels in [8, 8192]"),
              ("--margin", args.margin, lambda x: 0 <= x <= 64, "texels in [0, 64]")]
    for flag, value, ok, want in checks:
        if value is not None and not (math.isfinite(value) and ok(value)):
            return f"{flag} must be {want} (got {value})"
    return None


def handler(argv) -> int:
    from . import job as jobmod

    try:
        args = parser().parse_args(list(argv))
    except SystemExit as e:  # argparse already printed the reason
        return int(e.code or 0) if e.code not in (None, 0) else 0
    msg = invalid(args)
    if msg:  # before any work: the panel's properties would silently clamp it
        print(f"radiosity_bake: error: {msg}", file=sys.stderr, flush=True)
        return 1
    context = bpy.context
    props = context.scene.radiosity
    apply_args(props, args)

    def on_event(ev):
        if args.quiet:
            return
        if ev.kind == "WARN":
            print(f"radiosity_bake: warning: {ev.message}", flush=True)
        elif ev.kind in ("STATUS", "DONE"):
            print(f"radiosity_bake: [{ev.fraction * 100:5.1f}%] {ev.stage}: {ev.message}", flush=True)

    try:
        job = jobmod.prepare(context, props)
        for w in job.warnings:
            print(f"radiosity_bake: warning: {w}", flush=True)
        job.run(on_event=on_event)
        summary = jobmod.finish(context, props, job)
        if args.output:
            bpy.ops.wm.save_as_mainfile(filepath=bpy.path.abspath(args.output), copy=True)
    except jobmod.BakeError as e:
        print(f"radiosity_bake: error: {e}", file=sys.stderr, flush=True)
        return 1
    except Exception as e:  # a one-line reason, never a traceback as the only output
        print(f"radiosity_bake: error: {type(e).__name__}: {e}".splitlines()[0], file=sys.stderr, flush=True)
        return 1
    print(f"radiosity_bake: baked '{summary['attribute']}' on {summary['objects']} object(s), "
          f"{summary['points']} points in {summary['seconds']:.2f} s", flush=True)
    return 0
