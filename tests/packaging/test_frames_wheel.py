"""The ``videomocap_frames`` wheel (tools/build_frames.py) and how the solvers load it.

Built here at ``-O0`` (seconds; ``make build`` compiles ``-O1``): the wheel's files and
hashes, the solvers using its compiled frame Functions only when its key matches their
sources, and those giving the virtual machine's numbers.
"""

import base64
import hashlib
import os
import platform
import shutil
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
import test_manifest  # noqa: E402  (tests/packaging: its loader of tools/ scripts)

ROOT = Path(__file__).resolve().parents[2]

pytestmark = pytest.mark.skipif(
    sys.platform != "linux" or platform.machine() != "x86_64"
    or shutil.which(os.environ.get("CC") or "cc") is None or shutil.which("objdump") is None,
    reason="the frames wheel is built on Linux x86-64 with a C compiler and objdump")


build_frames = test_manifest.load("videomocap_tools_build_frames", ROOT / "tools" / "build_frames.py")


@pytest.fixture(scope="module")
def wheel(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("frames")
    return build_frames.ensure_wheel(tmp / build_frames.wheels.FRAMES_WHEEL, "-O0", say=lambda m: None)


def _fresh_frame_functions():
    from solvers.interpolation import framemodel
    framemodel.frame_functions.cache_clear()
    framemodel._MODES.clear()
    sys.modules.pop("videomocap_frames", None)
    return framemodel


@pytest.fixture
def framemodel():
    yield _fresh_frame_functions()
    _fresh_frame_functions()          # later tests get the virtual machine again


def _unpack(wheel, dest, key=None):
    with zipfile.ZipFile(wheel) as zf:
        zf.extractall(dest, [n for n in zf.namelist() if n.startswith("videomocap_frames/")])
    if key is not None:
        init = Path(dest) / "videomocap_frames" / "__init__.py"
        text = init.read_text()
        init.write_text("\n".join(f'KEY = "{key}"' if line.startswith("KEY = ") else line
                                  for line in text.splitlines()) + "\n")
    return dest


def test_the_wheel_holds_the_package_and_a_true_record(wheel):
    with zipfile.ZipFile(wheel) as zf:
        names = sorted(zf.namelist())
        assert names == sorted([
            "videomocap_frames/__init__.py", "videomocap_frames/frame-none-values.so",
            "videomocap_frames/frame-none-jacobians.so", "videomocap_frames-0.1.0.dist-info/METADATA",
            "videomocap_frames-0.1.0.dist-info/WHEEL", "videomocap_frames-0.1.0.dist-info/RECORD"])
        record = zf.read("videomocap_frames-0.1.0.dist-info/RECORD").decode().splitlines()
        for line in record:
            name, digest, size = line.split(",")
            if name.endswith("RECORD"):
                assert digest == size == ""
                continue
            data = zf.read(name)
            assert digest == "sha256=" + base64.urlsafe_b64encode(
                hashlib.sha256(data).digest()).rstrip(b"=").decode()
            assert int(size) == len(data)
        assert len(record) == len(names)
        assert "Tag: py3-none-manylinux_2_28_x86_64" in zf.read(
            "videomocap_frames-0.1.0.dist-info/WHEEL").decode()
        assert (zf.getinfo("videomocap_frames/frame-none-jacobians.so").external_attr >> 16) & 0o111
        init = zf.read("videomocap_frames/__init__.py").decode()
    from solvers.interpolation import framemodel
    assert f'KEY = "{framemodel._cache_key()}"' in init and 'FLAGS = "-O0"' in init


def test_a_current_wheel_is_kept_and_a_stale_one_is_recognised(wheel, tmp_path):
    said = []
    before = wheel.stat().st_mtime_ns
    assert build_frames.ensure_wheel(wheel, "-O0", say=said.append) == wheel
    assert wheel.stat().st_mtime_ns == before and "is current" in said[0]
    from solvers.interpolation import framemodel
    assert build_frames._key_and_flags(wheel) == (framemodel._cache_key(), "-O0")
    # the same package written with another key (the sources edited since it was built)
    stale = build_frames.write_wheel(_unpack(wheel, tmp_path / "src", key="0000") / "videomocap_frames",
                                     tmp_path / wheel.name)
    assert build_frames._key_and_flags(stale) == ("0000", "-O0")


def test_the_solvers_run_the_compiled_functions_with_the_virtual_machines_numbers(
        wheel, tmp_path, monkeypatch, framemodel):
    monkeypatch.delenv("VIDEOMOCAP_COMPILE", raising=False)
    vm = framemodel.frame_functions(())
    assert framemodel.frame_mode() == ("virtual machine (videomocap_frames is not installed (it ships in "
                                       "the Linux extension))")
    monkeypatch.syspath_prepend(str(_unpack(wheel, tmp_path)))
    framemodel = _fresh_frame_functions()
    shipped = framemodel.frame_functions(())
    assert framemodel.frame_mode() == "compiled with the extension"
    assert framemodel.frame_mode(("wrist.L",)).startswith("virtual machine (no compiled frame Functions")
    assert framemodel.frame_warning() is None and framemodel.frame_warning(("wrist.L",)) is None
    from solvers.interpolation import dynamics_link
    from solvers.skeleton import default_bone_lengths
    rng = np.random.default_rng(3)
    n = 3
    z = np.concatenate([rng.normal(size=(37, n)) * 0.3, rng.normal(size=(37, n)),
                        rng.normal(size=(37, n)) * 3, rng.uniform(size=(vm.values.size1_in(0) - 111, n)) * 0.1])
    L = default_bone_lengths(1.7)
    cam = framemodel.camera_vector(np.eye(3), [0, 0, 5.0], 900.0, [320, 240])
    # the sole's fourth number, the toe tip's reach: a shoe's, so that it is an input
    sole = [0.07, 0.02, 0.02, framemodel.SHOE_TIP_FRACTION]
    args = [z, L, dynamics_link.body_parameters(L, 65.0), sole, 0.8, 65.0 * 9.81,
            np.repeat(cam[:, None], n, axis=1)]
    for a, b in ((vm.values, shipped.values), (vm.jacobians, shipped.jacobians)):
        assert (a.class_name(), b.class_name()) == ("SXFunction", "External")
        for x, y in zip(a.map(n, "serial")(*args), b.map(n, "serial")(*args)):
            x, y = np.asarray(x), np.asarray(y)
            assert np.abs(x - y).max() <= 1e-12 * max(1.0, np.abs(x).max())


def test_a_package_from_other_sources_or_switched_off_is_not_used(wheel, tmp_path, monkeypatch, framemodel):
    monkeypatch.delenv("VIDEOMOCAP_COMPILE", raising=False)
    monkeypatch.syspath_prepend(str(_unpack(wheel, tmp_path / "stale", key="0123456789abcdef")))
    assert framemodel.frame_mode().startswith(
        "virtual machine (videomocap_frames is from another build (key 0123456789abcdef")
    # the user is told what to do, once per solve (tests/solvers would be slow here: the
    # pipeline's warning is checked below on a short generated clip)
    assert "uninstall VideoMocap" in framemodel.frame_warning()
    framemodel = _fresh_frame_functions()
    monkeypatch.syspath_prepend(str(_unpack(wheel, tmp_path / "good")))
    monkeypatch.setenv("VIDEOMOCAP_COMPILE", "0")
    assert framemodel.frame_mode() == "virtual machine"
    assert framemodel.frame_warning() is None


def test_compiling_on_this_machine_is_reported_as_such(wheel, tmp_path, monkeypatch, framemodel):
    # VIDEOMOCAP_COMPILE=-O0 loads libraries from the cache folder (compiling when missing);
    # the wheel's -O0 libraries are put there under the names it looks for, so nothing compiles
    unpacked = _unpack(wheel, tmp_path / "pkg") / "videomocap_frames"
    cache = tmp_path / "cache"
    cache.mkdir()
    key = framemodel._cache_key()
    for kind in ("values", "jacobians"):
        shutil.copy(unpacked / f"frame-none-{kind}.so", cache / f"frame-none-{kind}-{key}_O0.so")
    monkeypatch.setenv("VIDEOMOCAP_CACHE_DIR", str(cache))
    monkeypatch.setenv("VIDEOMOCAP_COMPILE", "-O0")
    ff = framemodel.frame_functions(())
    assert framemodel.frame_mode() == "compiled on this machine (-O0)"
    assert ff.jacobians.class_name() == "External"
    assert sorted(p.name for p in cache.glob("*.so")) == sorted(
        f"frame-none-{k}-{key}_O0.so" for k in ("values", "jacobians"))


def test_a_library_that_computes_something_else_is_not_used(wheel, tmp_path, monkeypatch, framemodel):
    # the right key, but a values library of another model (its outputs doubled): the check at
    # load compares it with the virtual machine once and keeps the virtual machine
    import casadi as ca
    monkeypatch.delenv("VIDEOMOCAP_COMPILE", raising=False)
    pkg = _unpack(wheel, tmp_path) / "videomocap_frames"
    vm = framemodel._vm_functions(())[1]["values"]
    ins = vm.sx_in()
    other = ca.Function(vm.name(), ins, [2 * o for o in vm.call(ins)], vm.name_in(), vm.name_out())
    framemodel.compile_into(other, str(pkg / "frame-none-values.so"), "-O0")
    monkeypatch.syspath_prepend(str(tmp_path))
    assert framemodel.frame_mode().startswith(
        "virtual machine (videomocap_frames's values disagree with the model: uninstall VideoMocap")
    assert framemodel.frame_warning().startswith("videomocap_frames's values disagree")
    assert framemodel.frame_functions(()).values.class_name() == "SXFunction"


def test_a_stale_package_is_reported_to_the_user_by_the_interpolation(wheel, tmp_path, monkeypatch, framemodel):
    from solvers.formats import parse_capture
    from solvers.interpolation.pipeline import interpolate
    from solvers.interpolation.reference import keyframe_result_from_truth
    from solvers.log import Log
    from solvers.scenes.cameras import static_camera
    from solvers.scenes.capture_builder import make_capture
    from solvers.scenes.motions import procedural_jump
    monkeypatch.delenv("VIDEOMOCAP_COMPILE", raising=False)
    monkeypatch.syspath_prepend(str(_unpack(wheel, tmp_path, key="0123456789abcdef")))
    m = procedural_jump(fps=15.0)
    doc, truth = make_capture(m, static_camera(m), keyframes=4, noise_px=0.0, track_noise_px=1.0, seed=0)
    capture = parse_capture(doc)
    log = Log()
    result = interpolate(capture, keyframe_result_from_truth(capture, truth), log)
    d = result.actors[0].diagnostics
    assert d["status"] == "converged"
    assert d["frame_functions"].startswith("virtual machine (videomocap_frames is from another build")
    said = [t for lv, t in log.messages if lv == "WARNING" and "1.3x slower" in t]
    assert len(said) == 1 and "uninstall VideoMocap in Preferences > Add-ons and install it again" in said[0]
    assert said[0] in d["warnings"]


def test_building_without_a_compiler_says_what_to_install(tmp_path):
    with pytest.raises(build_frames.FramesError, match=r"no C compiler 'no-such-compiler' on the PATH "
                       r"\(the Linux zip carries the compiled frame Functions: install a C compiler"):
        build_frames.build_package(tmp_path, "-O0", compiler="no-such-compiler")
