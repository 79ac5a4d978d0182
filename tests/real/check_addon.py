"""Checks an INSTALLED VideoMocap extension from inside Blender; prints PASS/FAIL lines.

Run in a Blender process started after the install (as a user restarting Blender), so
that Blender has put the extensions' site-packages on ``sys.path`` ahead of its own:

    blender -b --factory-startup --python-exit-code 1 --python tests/real/check_addon.py
    python tests/real/check_addon.py          # the bpy module (imports bpy itself)

with the same ``BLENDER_USER_RESOURCES`` as the install.  It enables the add-on the way
the Preferences do (wheels refreshed first), imports every module of the installed
package, runs casadi (IPOPT in a solver process, as the add-on does), scipy and OpenCV (contrib, video write/read) from
the bundled wheels, checks every operator the installed sources define is registered and
callable through bpy.ops, and disables the add-on again.  Exit status 1 on any failure.
"""

import importlib
import os
import pkgutil
import re
import sys
import tempfile
import traceback

import bpy  # noqa: F401  (a no-op inside Blender; starts the bpy module outside)
import addon_utils

REPO = "user_default"
PKG_ID = "videomocap"
MODULE = "bl_ext.{}.{}".format(REPO, PKG_ID)
WHEEL_MODULES = ("scipy", "cv2", "casadi")

results = []
operator_idnames = set()


def check(name):
    """Decorator: run the check now, record PASS/FAIL with the reason."""
    def run(fn):
        try:
            detail = fn()
        except Exception as ex:  # a failed check must not stop the others
            traceback.print_exc()
            results.append(False)
            print("FAIL: {}: {}: {}".format(name, type(ex).__name__, ex), flush=True)
        else:
            results.append(True)
            print("PASS: {}{}".format(name, ": " + detail if detail else ""), flush=True)
        return fn
    return run


def extension_site_packages():
    return os.path.join(bpy.utils.user_resource("EXTENSIONS"), ".local", "lib",
                        "python{}.{}".format(*sys.version_info[:2]), "site-packages")


def repo_directory():
    for repo in bpy.context.preferences.extensions.repos:
        if repo.module == REPO:
            return repo.directory
    raise AssertionError("no extension repository {!r}".format(REPO))


print("Blender {} (Python {}), numpy {}".format(
    bpy.app.version_string, sys.version.split()[0], importlib.import_module("numpy").__version__))


@check("extension installed")
def _():
    path = os.path.join(repo_directory(), PKG_ID, "blender_manifest.toml")
    assert os.path.isfile(path), "missing " + path
    import tomllib
    with open(path, "rb") as fh:
        manifest = tomllib.load(fh)
    return "{} {} in {}".format(manifest["id"], manifest["version"], os.path.dirname(path))


@check("add-on enabled")
def _():
    errors = []
    if MODULE not in {a.module for a in bpy.context.preferences.addons}:
        # What Preferences > Add-ons does: set the wheels up, then enable.
        addon_utils.extensions_refresh(ensure_wheels=True, addon_modules_pending=[MODULE])
        mod = addon_utils.enable(MODULE, default_set=True, handle_error=errors.append)
        assert mod is not None and not errors, "enable failed: {}".format(errors)
    loaded_default, loaded_state = addon_utils.check(MODULE)
    assert loaded_state, "addon_utils.check({}) says not loaded".format(MODULE)
    return MODULE


@check("bundled wheels on sys.path before other site-packages")
def _():
    site = extension_site_packages()
    assert os.path.isdir(site), "missing " + site
    found = sorted(os.listdir(site))
    for name in WHEEL_MODULES:
        assert name in found, "{} not installed in {}".format(name, site)
    assert "numpy" not in found, "a numpy was installed into " + site
    assert site in sys.path, site + " not on sys.path"
    import site as site_module
    others = [p for p in site_module.getsitepackages() if p in sys.path]
    before = [p for p in others if sys.path.index(p) < sys.path.index(site)]
    assert not before, "{} comes after {} on sys.path".format(site, before)
    return site


for _name in WHEEL_MODULES:
    @check("import {} from the bundled wheel".format(_name))
    def _(name=_name):
        module = importlib.import_module(name)
        origin = os.path.realpath(module.__file__)
        assert origin.startswith(os.path.realpath(extension_site_packages())), \
            "{} was imported from {}, not from the extension's wheel".format(name, origin)
        return "{} {}".format(module.__version__, origin)


@check("every module of the installed package imports")
def _():
    package = importlib.import_module(MODULE)
    names = []
    for info in pkgutil.walk_packages(package.__path__, MODULE + "."):
        if info.name.rsplit(".", 1)[-1] == "__main__":
            continue
        importlib.import_module(info.name)
        names.append(info.name)
    assert any(n.endswith(".videomocap_addon") for n in names)
    assert any(n.endswith(".solvers") for n in names)
    return "{} modules".format(len(names))


_IPOPT_SCRIPT = """
import casadi
x = casadi.MX.sym("x", 2)
# Nearest point of the line x0 + x1 = 1 to (1, 2): exactly (0, 1).
f = (x[0] - 1) ** 2 + (x[1] - 2) ** 2
solver = casadi.nlpsol("s", "ipopt", {"x": x, "f": f, "g": x[0] + x[1]},
                       {"ipopt.print_level": 0, "ipopt.sb": "yes", "print_time": False})
sol = solver(x0=[5.0, -3.0], lbg=1.0, ubg=1.0)
assert solver.stats()["success"], solver.stats()["return_status"]
print(" ".join(repr(float(v)) for v in sol["x"].full().ravel()))
"""


def in_solver_process(script):
    """Run ``script`` in a child process built by the add-on's job runner; its stdout.

    The add-on never loads IPOPT into Blender's own process: in Debian's Blender 4.3
    (jemalloc) that makes Blender abort at quit.  It runs the solvers in such a child.
    """
    import subprocess
    jobs = importlib.import_module(MODULE + ".videomocap_addon.jobs")
    proc = subprocess.run([jobs.python_executable(), "-c", script],
                          env=jobs.solver_environment(), cwd=jobs.extension_root(),
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr.strip().splitlines()[-1:] or proc.returncode
    return proc.stdout, jobs.python_executable()


@check("casadi solves an NLP with IPOPT in a solver process, as the add-on runs it")
def _():
    out, python = in_solver_process(_IPOPT_SCRIPT)
    xs = [float(v) for v in out.split()]
    assert max(abs(xs[0]), abs(xs[1] - 1)) < 1e-8, xs
    return "x* = ({:.6f}, {:.6f}) by {}".format(xs[0], xs[1], python)


_FRAMES_SCRIPT = """
from solvers.interpolation import framemodel
print(framemodel.frame_mode())
"""


@check("the solver process runs the frame Functions compiled with the extension (Linux)")
def _():
    # The Linux zip carries them as the videomocap_frames wheel (tools/build_frames.py); the
    # solvers load it only when it was built from the installed sources.
    mode = in_solver_process(_FRAMES_SCRIPT)[0].strip().splitlines()[-1]
    expected = "compiled with the extension" if sys.platform == "linux" else "virtual machine"
    assert mode.startswith(expected), mode
    return mode


@check("scipy least_squares and sparse solve")
def _():
    import numpy as np
    from scipy.optimize import least_squares
    from scipy.sparse import diags
    from scipy.sparse.linalg import spsolve
    t = np.linspace(0, 1, 50)
    y = 2.0 * np.exp(-3.0 * t)
    res = least_squares(lambda p: p[0] * np.exp(-p[1] * t) - y, [1.0, 1.0])
    assert res.success and np.allclose(res.x, [2.0, 3.0], atol=1e-6), res.x
    a = diags([[-1.0] * 9, [4.0] * 10, [-1.0] * 9], [-1, 0, 1], format="csc")
    b = np.arange(10.0)
    assert np.allclose(a @ spsolve(a, b), b)
    return "fit ({:.6f}, {:.6f})".format(*res.x)


@check("OpenCV (contrib) writes and reads a video, tracks a blob")
def _():
    import cv2
    import numpy as np
    assert hasattr(cv2, "ximgproc"), "cv2 has no contrib module ximgproc"
    frames = []
    for i in range(10):
        img = np.zeros((120, 160, 3), np.uint8)
        cv2.circle(img, (40 + 5 * i, 60), 8, (255, 255, 255), -1)
        frames.append(img)
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "blob.avi")
        writer = cv2.VideoWriter(path, cv2.VideoWriter_fourcc(*"MJPG"), 25, (160, 120))
        assert writer.isOpened(), "VideoWriter did not open"
        for img in frames:
            writer.write(img)
        writer.release()
        cap = cv2.VideoCapture(path)
        read = []
        while True:
            ok, img = cap.read()
            if not ok:
                break
            read.append(img)
        cap.release()
    assert len(read) == len(frames), "read {} of {} frames".format(len(read), len(frames))
    g0, g1 = (cv2.cvtColor(read[k], cv2.COLOR_BGR2GRAY) for k in (0, 1))
    p1, status, _err = cv2.calcOpticalFlowPyrLK(
        g0, g1, np.array([[[40.0, 60.0]]], np.float32), None, winSize=(21, 21))
    assert status.ravel()[0] == 1 and abs(p1[0, 0, 0] - 45.0) < 1.0, p1
    return "cv2 {}, {} frames, flow dx = {:.2f} px".format(
        cv2.__version__, len(read), float(p1[0, 0, 0] - 40.0))


@check("a phone's turned clip: the tracker reads the frames as this Blender shows them")
def _():
    from pathlib import Path

    import numpy as np
    helpers = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "helpers")
    sys.path.insert(0, helpers)
    try:
        import lens_movie
    finally:
        sys.path.remove(helpers)
    camera_io = importlib.import_module(MODULE + ".videomocap_addon.camera_io")
    video = importlib.import_module(MODULE + ".solvers.tracking.video")
    w, h = 160, 120
    upright = []
    for i in range(3):
        img = np.zeros((h, w, 3), np.uint8)
        img[:40, :40] = 255       # white top-left, grey top-right: no turn or mirror equals another
        img[:40, -40:] = 120
        upright.append(img)
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "IMG_0005.MOV")
        stored = lens_movie.stored_turned(upright, 90)
        data = lens_movie.write_movie(Path(tmp) / "stored.mp4", stored)
        with open(path, "wb") as fh:
            fh.write(lens_movie.with_display_rotation(data, 90))
        clip = bpy.data.movieclips.load(path)
        shown = tuple(clip.size)
        rotation = camera_io.shown_rotation(clip)
        image = bpy.data.images.load(path)
        blender = np.array(image.pixels[:]).reshape(image.size[1], image.size[0], 4)[::-1, :, :3] * 255
        ours = next(video.read_frames(path, 1, 1, shown[0], shown[1], rotation))[1][:, :, ::-1]
        bpy.data.images.remove(image)
        bpy.data.movieclips.remove(clip)
    assert ours.shape == blender.shape, (ours.shape, blender.shape)
    diff = float(np.abs(ours - blender).mean())
    assert diff < 3.0, diff
    return "Blender shows {}x{}, the capture's rotation_deg {}, mean difference {:.2f} of 255".format(
        shown[0], shown[1], rotation, diff)


@check("every operator the add-on defines is registered")
def _():
    package_dir = os.path.join(repo_directory(), PKG_ID, "videomocap_addon")
    idnames = set()
    for folder, _dirs, files in os.walk(package_dir):
        for fname in files:
            if fname.endswith(".py"):
                with open(os.path.join(folder, fname), encoding="utf-8") as fh:
                    idnames.update(re.findall(r'bl_idname\s*=\s*"(videomocap\.\w+)"', fh.read()))
    assert idnames, "no operator bl_idname found in " + package_dir
    missing = []
    for idname in sorted(idnames):
        category, name = idname.split(".")
        op = getattr(getattr(bpy.ops, category), name)
        try:
            op.get_rna_type()
            operator_idnames.add(idname)
        except KeyError:
            missing.append(idname)
    assert not missing, "not registered: {}".format(missing)
    return ", ".join(sorted(idnames))


@check("add-on disables cleanly")
def _():
    errors = []
    addon_utils.disable(MODULE, default_set=True, handle_error=errors.append)
    assert not errors, errors
    assert not addon_utils.check(MODULE)[1], "still loaded"
    left = []
    for idname in sorted(operator_idnames):
        category, name = idname.split(".")
        try:
            getattr(getattr(bpy.ops, category), name).get_rna_type()
            left.append(idname)
        except KeyError:
            pass
    assert not left, "operators still registered: {}".format(left)
    return "{} operators unregistered".format(len(operator_idnames))


failed = results.count(False)
print("{}: {} passed, {} failed".format("check_addon", results.count(True), failed), flush=True)
sys.stderr.flush()
if not bpy.app.binary_path and bpy.app.version < (4, 3, 0):
    # The bpy 4.2 module crashes in Python's teardown once a PointerProperty with a poll
    # callback was registered (see tests/blender/conftest.py): exit before it.
    os._exit(1 if failed else 0)
sys.exit(1 if failed else 0)
