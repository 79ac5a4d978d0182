"""Helpers shared by the scripts that drive a REAL Blender's UI
(tests/real/annotate_ui.py, tests/real/guide_screenshots.py).

Two ways to get the add-on into that Blender: :func:`install_addon` links the
source folder as a local extension repository (annotate_ui.py);
:func:`enable_installed` enables the zip installed beforehand with
``blender --command extension install-file`` (guide_screenshots.py), as a user
installs it.

bpy-free at import (the scripts' ``--prepare`` step runs in the venv): the
functions that need Blender take its ``bpy`` module. The scripts run as
``blender --python /project/tests/real/<script>.py``, which does not put the
script's folder on ``sys.path``: they insert it before importing this module.
"""

import os
import sys
import tempfile
import traceback

ADDON_MODULE = "bl_ext.vm_source.videomocap"

_cleanup = []  # temporary folders to remove when leaving


class Checks:
    """PASS/FAIL lines to stdout and ``<out_dir>/log.txt``; ``title`` names the summary."""

    def __init__(self, out_dir, title):
        os.makedirs(out_dir, exist_ok=True)
        self.title = title
        self.log = open(os.path.join(out_dir, "log.txt"), "w")
        self.passed = self.failed = 0

    def say(self, text):
        print(text, flush=True)
        self.log.write(text + "\n")
        self.log.flush()

    def check(self, name, ok, detail=""):
        if ok:
            self.passed += 1
        else:
            self.failed += 1
        self.say(f"{'PASS' if ok else 'FAIL'}: {name}" + (f": {detail}" if detail else ""))
        return ok


def run_steps(bpy, checks, make_steps):
    """Run the generator ``make_steps(bpy, checks)`` from a timer, so that the UI
    draws and handles events between steps: each step yields the delay (s)
    before the next. An exception fails the run and quits."""
    steps = make_steps(bpy, checks)

    def tick():
        try:
            delay = next(steps)
        except StopIteration:
            return None
        except Exception:
            checks.check("script ran to the end", False, traceback.format_exc())
            quit_blender(bpy, checks)
            return None
        return delay

    bpy.app.timers.register(tick, first_interval=1.0, persistent=True)


def quit_blender(bpy, checks):
    """Print the summary, remove the temporary extension repositories, quit
    (exit status 1 on a failure)."""
    checks.say(f"{checks.title}: {checks.passed} passed, {checks.failed} failed")
    checks.log.close()
    for folder in _cleanup:  # the link to the repository, then its folder
        os.remove(os.path.join(folder, "videomocap"))
        os.rmdir(folder)
    if checks.failed:
        os._exit(1)  # Blender's own quit returns 0 whatever happened
    with bpy.context.temp_override(window=bpy.context.window_manager.windows[0]):
        bpy.ops.wm.quit_blender()


def install_addon(bpy, checks, root, operator=None):
    """Install the add-on from the source folder ``root``, as a local extension
    repository (a temporary folder holding a link to it), and check it is
    enabled (and that ``bpy.ops.videomocap.<operator>`` exists when given).
    Returns the add-on's module name."""
    import addon_utils

    folder = tempfile.mkdtemp(prefix="vm-ext-")
    os.symlink(root, os.path.join(folder, "videomocap"))
    _cleanup.append(folder)
    repo = bpy.context.preferences.extensions.repos.new(
        name="VideoMocap source", module="vm_source", custom_directory=folder, source='USER')
    repo.use_custom_directory = True
    bpy.ops.extensions.repo_refresh_all()
    module = ADDON_MODULE
    bpy.ops.preferences.addon_enable(module=module)
    ok = module in {m.__name__ for m in addon_utils.modules()} and addon_utils.check(module)[1]
    if operator is not None:
        ok = ok and hasattr(bpy.ops.videomocap, operator)
    checks.check("add-on installed and enabled", ok, module)
    return module


def enable_installed(bpy, checks, module="bl_ext.user_default.videomocap"):
    """Enable the extension installed from its zip (``blender --command extension
    install-file -r user_default -e ZIP``, before this Blender started) in this
    factory-startup session, wheels included. Returns the module, or None
    (a FAIL line says why)."""
    import addon_utils
    import importlib

    errors = []
    addon_utils.extensions_refresh(ensure_wheels=True, addon_modules_pending=[module])
    mod = addon_utils.enable(module, default_set=True, handle_error=errors.append)
    ok = mod is not None and not errors and addon_utils.check(module)[1]
    checks.check("extension installed from the zip and enabled", ok,
                 module if ok else "; ".join(str(e) for e in errors) or "not found")
    return importlib.import_module(module) if ok else None


def docs_requested():
    """``--docs`` after ``--``: copy the screenshots into docs/images/."""
    return "--" in sys.argv and "--docs" in sys.argv[sys.argv.index("--") + 1:]


def goto(scene, frame):
    """Change frame as the UI does (the Clip Editor shows that frame's image)."""
    scene.frame_current = frame
    scene.frame_set(frame)
