"""Shared fixtures for the tests that use the bpy module (Blender as a Python module).

- ``BLENDER_USER_RESOURCES`` points at a fresh temporary folder before bpy is imported,
  so tests never read or write the developer's ``~/.config/blender``.
- The repository root is imported as the package ``videomocap``, the way Blender imports
  an installed extension (``bl_ext.user_default.videomocap``): the add-on is then
  ``videomocap.videomocap_addon`` and its relative imports (``from ..solvers import
  formats``) resolve to ``videomocap.solvers``.  In these tests import the numerics as
  ``from videomocap.solvers import ...`` (not ``solvers``), or exception classes and the
  like come from a second copy of the modules.
- ``addon`` (session): ``videomocap.register()`` once; ``videomocap.unregister()`` at the
  end.  It skips the requesting test while ``videomocap_addon/__init__.py`` does not exist.
- ``empty_scene`` (function): the add-on registered and the file reset with
  ``bpy.ops.wm.read_homefile(use_empty=True)`` (which keeps registered classes); returns
  the scene.
- ``gen`` (session): the generated jump clip of ``tests/helpers/annotation_scene.py``
  (rendered once per session), for the annotation, keypoint-import and scene-line tests.
"""

import atexit
import importlib.util
import os
import shutil
import sys
import tempfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
PACKAGE = "videomocap"

if "bpy" in sys.modules:
    # Too late to isolate the user folder: bpy read it when it was imported.
    raise RuntimeError("bpy was imported before tests/blender/conftest.py could set "
                       "BLENDER_USER_RESOURCES; do not import bpy from a top-level conftest")

_user_resources = tempfile.mkdtemp(prefix="videomocap-blender-user-")
os.environ["BLENDER_USER_RESOURCES"] = _user_resources
atexit.register(shutil.rmtree, _user_resources, ignore_errors=True)

import bpy  # noqa: E402  (must follow BLENDER_USER_RESOURCES)


def _import_root_package():
    if PACKAGE in sys.modules:
        return sys.modules[PACKAGE]
    spec = importlib.util.spec_from_file_location(
        PACKAGE, ROOT / "__init__.py", submodule_search_locations=[str(ROOT)])
    module = importlib.util.module_from_spec(spec)
    sys.modules[PACKAGE] = module
    try:
        spec.loader.exec_module(module)
    except BaseException:
        del sys.modules[PACKAGE]
        raise
    return module


videomocap = _import_root_package()


def addon_missing_reason():
    """Why the add-on cannot be registered yet, or None when it can."""
    if not (ROOT / "videomocap_addon" / "__init__.py").is_file():
        return "videomocap_addon/__init__.py does not exist yet"
    return None


@pytest.fixture(scope="session")
def addon():
    """The root package ``videomocap`` with the add-on registered (once per session)."""
    reason = addon_missing_reason()
    if reason:
        pytest.skip(reason)
    videomocap.register()
    try:
        yield videomocap
    finally:
        videomocap.unregister()


@pytest.fixture(scope="session")
def gen(tmp_path_factory):
    """The generated jump seen by a static camera (``annotation_scene.generated_scene``)."""
    spec = importlib.util.spec_from_file_location(
        "_vm_test_load", ROOT / "tests" / "helpers" / "load.py")
    load = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(load)
    return load.helper("annotation_scene").generated_scene(tmp_path_factory.mktemp("generated") / "jump")


@pytest.fixture
def empty_scene(addon):
    """An empty file (add-on still registered); returns its scene."""
    result = bpy.ops.wm.read_homefile(use_empty=True)
    assert result == {"FINISHED"}, result
    return bpy.context.scene


# bpy 4.2's module build crashes (SIGSEGV) while Python shuts down once a PointerProperty
# with a ``poll`` callback has been registered, after every test has run and even after
# unregistering (measured with bpy 4.2.23; bpy 5.0.1 and the real Blender 4.3 exit
# cleanly).  Under that version only, end the process with pytest's own exit status
# before the interpreter's teardown, so `make test-compat` reports the tests' result.
_BPY_EXIT_CRASHES = bpy.app.version < (4, 3, 0)


@pytest.hookimpl(trylast=True)
def pytest_unconfigure(config):
    if _BPY_EXIT_CRASHES:
        status = getattr(config, "_videomocap_exitstatus", 1)
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(int(status))


def pytest_sessionfinish(session, exitstatus):
    session.config._videomocap_exitstatus = exitstatus
