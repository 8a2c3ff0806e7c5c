"""`make demo`: build the extension, install it into a temporary Blender user directory,
bake the Cornell box, and write

    out/cornell_baked.blend   the scene with the baked `Radiosity` colour attributes
    out/report.json           the run report
    out/cornell.png           a Cycles render from the camera of the baked colours (preview material)

    python tools/demo.py [--error E] [--time-limit S] [--no-importance] [--out DIR]
"""
import argparse
import os
import shutil
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)
sys.path.insert(0, os.path.join(ROOT, "tools"))

import ext  # noqa: E402


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--error", type=float, default=0.01)
    ap.add_argument("--time-limit", type=float, default=60.0, help="refinement seconds (0 = none)")
    ap.add_argument("--no-importance", action="store_true")
    ap.add_argument("--out", default=os.path.join(ROOT, "out"))
    args = ap.parse_args(argv)
    out = os.path.abspath(args.out)
    os.makedirs(out, exist_ok=True)

    user = tempfile.mkdtemp(prefix="radiosity-bake-demo-")
    try:
        zip_path = ext.zip_for_platform(ext.build())
        print(f"demo: built {os.path.relpath(zip_path, ROOT)}")
        # The user directory must be chosen before bpy starts.
        os.environ.update({k: v for k, v in ext.sandbox_env(user).items() if k in ("HOME", "BLENDER_USER_RESOURCES")})
        import bpy

        bpy.ops.extensions.package_install_files(filepath=zip_path, repo="user_default", enable_on_install=True)
        print(f"demo: installed into {user} as {ext.ADDON_MODULE}")
        bpy.ops.wm.read_factory_settings(use_empty=True)
        import addon_utils

        addon_utils.enable(ext.ADDON_MODULE, default_set=True)
        from tests.scenes.cornell_bpy import build_cornell

        build_cornell()
        s = bpy.context.scene.radiosity
        s.selection = "ALL"
        s.use_importance = not args.no_importance
        s.error_threshold = args.error
        s.time_limit = args.time_limit
        s.report_path = os.path.join(out, "report.json")
        t0 = time.time()
        result = bpy.ops.radiosity.bake()
        if result != {"FINISHED"}:
            print("demo: bake failed", file=sys.stderr)
            return 1
        print(f"demo: baked in {time.time() - t0:.1f} s: {s.last_report}")
        blend = os.path.join(out, "cornell_baked.blend")
        bpy.ops.wm.save_as_mainfile(filepath=blend)
        print(f"demo: wrote {blend}")

        # Render what was baked: every object shows its attribute as emission (no lighting of its own),
        # so the picture is the bake itself; Standard view transform shows the values unchanged.
        s.use_preview_material = True
        scene = bpy.context.scene
        scene.render.engine = "CYCLES"
        scene.cycles.device = "CPU"
        scene.cycles.samples = 16
        scene.cycles.use_denoising = False
        scene.cycles.max_bounces = 0
        scene.view_settings.view_transform = "Standard"
        scene.render.image_settings.file_format = "PNG"
        scene.render.filepath = os.path.join(out, "cornell.png")
        bpy.ops.render.render(write_still=True)
        print(f"demo: wrote {scene.render.filepath}")
        return 0
    finally:
        shutil.rmtree(user, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main())
