"""Blender-side tests: build the extension zip, install it into a temporary user directory, use it.

bpy is imported in the pytest process (after HOME / BLENDER_USER_RESOURCES point into a
temporary directory, so nothing touches the real user's Blender). The session fixture
``addon`` builds the zips with the bpy wheel's blender_ext.py and installs this
platform's zip with ``extensions.package_install_files``; ``fresh`` gives each test an
empty factory scene with the add-on enabled. Tests drive the *installed* package
(``bl_ext.user_default.radiosity_bake``), so they test what users get.
"""
import atexit
import importlib
import os
import shutil
import sys
import tempfile

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path.insert(0, os.path.join(ROOT, "tools"))
sys.path.insert(0, ROOT)

import ext  # noqa: E402

_USER = tempfile.mkdtemp(prefix="radiosity-bake-user-")
os.environ.update({k: v for k, v in ext.sandbox_env(_USER).items() if k in ("HOME", "BLENDER_USER_RESOURCES")})
atexit.register(shutil.rmtree, _USER, True)

bpy = pytest.importorskip("bpy")


@pytest.fixture(scope="session")
def addon(tmp_path_factory):
    """The installed, enabled add-on package (built from this working tree)."""
    zips = ext.build(str(tmp_path_factory.mktemp("dist")))
    zip_path = ext.zip_for_platform(zips)
    bpy.ops.extensions.package_install_files(filepath=zip_path, repo="user_default", enable_on_install=True)
    assert ext.ADDON_MODULE in bpy.context.preferences.addons
    return importlib.import_module(ext.ADDON_MODULE)


@pytest.fixture
def fresh(addon):
    """An empty factory scene with the add-on enabled; returns the add-on package."""
    import addon_utils

    bpy.ops.wm.read_factory_settings(use_empty=True)
    addon_utils.enable(ext.ADDON_MODULE, default_set=True)
    return addon


@pytest.fixture
def mod(fresh):
    """Submodules of the installed add-on: mod('operators.export')."""
    return lambda name: importlib.import_module(f"{ext.ADDON_MODULE}.{name}")


_EXIT_STATUS = [0]


def pytest_sessionfinish(session, exitstatus):
    _EXIT_STATUS[0] = int(exitstatus)


def pytest_unconfigure(config):
    """bpy 4.2 crashes (SIGSEGV) while the interpreter tears its module down, after every test
    has passed; the crash would be the run's exit code. Leave with pytest's own status instead,
    once the report is printed (4.x only: 5.0 exits cleanly)."""
    if bpy.app.version < (5, 0, 0):
        shutil.rmtree(_USER, True)
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(_EXIT_STATUS[0])
