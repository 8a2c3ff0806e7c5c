"""Build and install the extension without a Blender binary.

    python tools/ext.py wheels     download the embreex wheels the manifest lists into wheels/
    python tools/ext.py build      validate, then build dist/radiosity_bake-<ver>-<platform>.zip
    python tools/ext.py install USER_DIR   build (if needed) and install the zip for this platform

Uses the bpy wheel's own copy of Blender's extension tool (blender_ext.py), which
runs with plain Python. Imported by tests/blender and tools/demo.py too.
"""
from __future__ import annotations

import glob
import importlib.util
import os
import platform
import subprocess
import sys
import tomllib

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
DIST = os.path.join(ROOT, "dist")
WHEELS = os.path.join(ROOT, "wheels")
ADDON_MODULE = "bl_ext.user_default.radiosity_bake"

# (version, pip platform tag) for every wheel in the manifest; DESIGN.md lists why 2.17 for macos-x64.
EMBREEX_WHEELS = [
    ("4.4.0.post1", "manylinux_2_28_x86_64"),
    ("4.4.0.post1", "win_amd64"),
    ("4.4.0.post1", "macosx_13_0_arm64"),
    ("2.17.7.post7", "macosx_10_9_x86_64"),
]


def manifest() -> dict:
    with open(os.path.join(ROOT, "blender_manifest.toml"), "rb") as f:
        return tomllib.load(f)


def blender_ext() -> str:
    """Path of blender_ext.py inside the installed bpy wheel (found without importing bpy)."""
    spec = importlib.util.find_spec("bpy")
    if spec is None or not spec.origin:
        raise SystemExit("bpy is not installed in this Python (run `make venv`)")
    hits = glob.glob(os.path.join(os.path.dirname(spec.origin), "*", "scripts", "addons_core", "bl_pkg", "cli",
                                  "blender_ext.py"))
    if not hits:
        raise SystemExit("blender_ext.py not found in the bpy wheel")
    return hits[0]


def download_wheels() -> None:
    missing = [w for w in manifest().get("wheels", []) if not os.path.exists(os.path.join(ROOT, w))]
    if not missing:
        return
    os.makedirs(WHEELS, exist_ok=True)
    for version, plat in EMBREEX_WHEELS:
        subprocess.run([sys.executable, "-m", "pip", "download", "--quiet", "--no-deps", "--only-binary=:all:",
                        "--python-version", "3.11", "--platform", plat, "-d", WHEELS, f"embreex=={version}"],
                       check=True)
    still = [w for w in manifest().get("wheels", []) if not os.path.exists(os.path.join(ROOT, w))]
    if still:
        raise SystemExit(f"wheels listed in blender_manifest.toml but not downloaded: {still}")


def _run_ext(*args: str) -> None:
    subprocess.run([sys.executable, blender_ext(), *args], check=True)


def build(output_dir: str = DIST) -> list[str]:
    """Validate and build one zip per platform; returns the zip paths."""
    download_wheels()
    _run_ext("validate", ROOT)
    os.makedirs(output_dir, exist_ok=True)
    m = manifest()
    for old in glob.glob(os.path.join(output_dir, f"{m['id']}-{m['version']}-*.zip")):
        os.remove(old)
    _run_ext("build", "--source-dir", ROOT, "--output-dir", output_dir, "--split-platforms")
    return sorted(glob.glob(os.path.join(output_dir, f"{m['id']}-{m['version']}-*.zip")))


def platform_tag() -> str:
    machine = platform.machine().lower()
    arch = "arm64" if machine in ("arm64", "aarch64") else "x64"
    system = {"darwin": "macos", "win32": "windows"}.get(sys.platform, "linux")
    return f"{system}-{arch}"


def zip_for_platform(zips: list[str]) -> str:
    tag = platform_tag().replace("-", "_")
    hits = [z for z in zips if z.endswith(f"-{tag}.zip")]
    if not hits:
        raise SystemExit(f"no zip for platform {tag} among {zips}")
    return hits[0]


INSTALL_SNIPPET = """
import sys, bpy
zip_path = sys.argv[-1]
bpy.ops.extensions.package_install_files(filepath=zip_path, repo='user_default', enable_on_install=True)
import addon_utils
assert {module!r} in bpy.context.preferences.addons, 'extension not enabled after install'
bpy.ops.wm.save_userpref()
"""


def install(user_dir: str, zip_path: str | None = None) -> str:
    """Install the zip into a fresh Blender user directory (a subprocess, so this Python stays clean).

    Blender reads ``BLENDER_USER_RESOURCES`` for its user directories; HOME is set too so nothing
    leaks into the real home. Returns the zip installed.
    """
    if zip_path is None:
        zip_path = zip_for_platform(build())
    os.makedirs(user_dir, exist_ok=True)
    subprocess.run([sys.executable, "-c", INSTALL_SNIPPET.format(module=ADDON_MODULE), zip_path],
                   env=sandbox_env(user_dir), check=True)
    return zip_path


def sandbox_env(user_dir: str) -> dict:
    env = dict(os.environ)
    env["HOME"] = user_dir
    env["BLENDER_USER_RESOURCES"] = os.path.join(user_dir, "blender")
    return env


def main(argv: list[str]) -> int:
    if not argv or argv[0] not in ("wheels", "build", "install"):
        print(__doc__)
        return 2
    if argv[0] == "wheels":
        download_wheels()
    elif argv[0] == "build":
        for z in build():
            print(z)
    else:
        print(install(argv[1]))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
