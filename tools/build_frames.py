"""Build the ``videomocap_frames`` wheel: the interpolation's frame Functions compiled to C.

The Linux extension carries it (``tools/wheels.py``, ``make build``); the solvers load
it through ``solvers/interpolation/shipped_frames.py`` when its key matches their
sources.  Usage (the project's venv, on Linux x86-64 with a C compiler)::

    .venv/bin/python tools/build_frames.py [--out wheels/NAME.whl] [--flags -O1]
    .venv/bin/python tools/build_frames.py --unpack out/frames   # for benchmarks:
        PYTHONPATH=out/frames .venv/bin/python benchmarks/interpolation.py ...

A wheel already there is kept while its key (sources and casadi version) and flags match.
Compiling takes about half a minute at ``-O1``.
"""

import argparse
import base64
import hashlib
import os
import platform
import re
import shutil
import subprocess
import sys
import tempfile
import zipfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tools"))

import wheels  # noqa: E402

# the newest glibc symbol version the library may need: the platform floor of the Linux zip
# (casadi's manylinux_2_28 wheel)
GLIBC_FLOOR = (2, 28)


class FramesError(Exception):
    """Building the wheel failed; the message says what and how to fix it."""


def _key_and_flags(wheel):
    """(KEY, FLAGS) recorded in an existing wheel, or (None, None)."""
    try:
        with zipfile.ZipFile(wheel) as zf:
            text = zf.read("videomocap_frames/__init__.py").decode("utf-8")
    except (OSError, KeyError, zipfile.BadZipFile):
        return None, None
    key = re.search(r'^KEY = "([^"]*)"', text, re.M)
    flags = re.search(r'^FLAGS = "([^"]*)"', text, re.M)
    return (key.group(1) if key else None), (flags.group(1) if flags else None)


def check_glibc(path):
    """Raise when the library ``path`` needs a glibc newer than ``GLIBC_FLOOR``."""
    tool = shutil.which("objdump")
    if tool is None:
        raise FramesError("objdump (binutils) is needed to check the library's glibc symbols")
    out = subprocess.run([tool, "-T", str(path)], capture_output=True, text=True, check=True).stdout
    need = sorted({tuple(int(p) for p in v.split(".")) for v in re.findall(r"GLIBC_([0-9.]+)", out)})
    if need and need[-1] > GLIBC_FLOOR:
        raise FramesError("{} needs glibc {} (the Linux zip promises {}); build on an older "
                          "system".format(os.path.basename(path), ".".join(map(str, need[-1])),
                                          ".".join(map(str, GLIBC_FLOOR))))


def build_package(dest, flags="-O1", compiler=None):
    """Compile the frame Functions into ``dest/videomocap_frames``; returns the folder."""
    from solvers.interpolation import framemodel, shipped_frames
    if sys.platform != "linux" or platform.machine() != "x86_64":
        raise FramesError("the frame Functions' wheel is built for linux-x64 on Linux x86-64 "
                          "(this is {} {})".format(sys.platform, platform.machine()))
    fns = {}
    for tag in shipped_frames.TAGS:
        if tag != "frame-none":
            raise FramesError("tools/build_frames.py knows frame-none only, not " + tag)
        fns[tag] = framemodel._vm_functions(())[1]

    def compile_to(tag, kind, path):
        try:
            framemodel.compile_into(fns[tag][kind], path, flags, compiler)
        except RuntimeError as ex:
            raise FramesError(f"{ex} (the Linux zip carries the compiled frame Functions: install a "
                              "C compiler, e.g. gcc, or name one in CC)") from None
        check_glibc(path)

    return shipped_frames.write_package(str(dest), framemodel._cache_key(), compile_to, flags)


def _record_hash(data):
    return "sha256=" + base64.urlsafe_b64encode(hashlib.sha256(data).digest()).rstrip(b"=").decode()


def write_wheel(package_dir, wheel):
    """Pack ``package_dir`` (a ``videomocap_frames`` folder) as the wheel file ``wheel``."""
    name, version, py, abi, plat = Path(wheel).name[:-len(".whl")].split("-")
    dist_info = f"{name}-{version}.dist-info"
    files = {}
    for p in sorted(Path(package_dir).iterdir()):
        if p.is_file() and p.suffix in (".py", ".so"):
            files[f"videomocap_frames/{p.name}"] = p.read_bytes()
    files[f"{dist_info}/METADATA"] = (
        "Metadata-Version: 2.1\nName: videomocap-frames\nVersion: {}\n"
        "Summary: VideoMocap's interpolation frame Functions compiled to C\n"
        "License: GPL-3.0-or-later\n".format(version)).encode()
    files[f"{dist_info}/WHEEL"] = (
        "Wheel-Version: 1.0\nGenerator: videomocap tools/build_frames.py\nRoot-Is-Purelib: false\n"
        "Tag: {}-{}-{}\n".format(py, abi, plat)).encode()
    record = "".join(f"{n},{_record_hash(d)},{len(d)}\n" for n, d in files.items())
    files[f"{dist_info}/RECORD"] = (record + f"{dist_info}/RECORD,,\n").encode()
    Path(wheel).parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=str(Path(wheel).parent), suffix=".tmp")
    os.close(fd)
    with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as zf:
        for n, d in files.items():
            info = zipfile.ZipInfo(n, date_time=(2026, 1, 1, 0, 0, 0))
            info.external_attr = (0o755 if n.endswith(".so") else 0o644) << 16
            info.compress_type = zipfile.ZIP_DEFLATED
            zf.writestr(info, d)
    os.chmod(tmp, 0o644)
    os.replace(tmp, wheel)           # a half-written wheel is never left under the name
    return Path(wheel)


def ensure_wheel(wheel, flags="-O1", compiler=None, say=print):
    """Build ``wheel`` unless it exists with the running sources' key and these flags."""
    from solvers.interpolation import framemodel
    key = framemodel._cache_key()
    if _key_and_flags(wheel) == (key, flags):
        say("{} is current (key {})".format(Path(wheel).name, key))
        return Path(wheel)
    say("compiling the frame Functions ({}, about half a minute) into {}".format(flags, Path(wheel).name))
    with tempfile.TemporaryDirectory() as tmp:
        folder = build_package(tmp, flags, compiler)
        return write_wheel(folder, wheel)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", default=str(ROOT / wheels.WHEEL_DIR / wheels.FRAMES_WHEEL))
    ap.add_argument("--flags", default="-O1", choices=["-O0", "-O1", "-O2", "-O3"])
    ap.add_argument("--unpack", metavar="DIR", help="also unpack the wheel into DIR (for PYTHONPATH)")
    args = ap.parse_args(argv)
    try:
        wheel = ensure_wheel(args.out, args.flags)
    except FramesError as ex:
        print("build_frames: FAILED:", ex, file=sys.stderr)
        return 1
    if args.unpack:
        target = Path(args.unpack)
        shutil.rmtree(target / "videomocap_frames", ignore_errors=True)
        with zipfile.ZipFile(wheel) as zf:
            zf.extractall(target, [n for n in zf.namelist() if n.startswith("videomocap_frames/")])
        for so in (target / "videomocap_frames").glob("*.so"):
            so.chmod(0o755)
        print("build_frames: unpacked into", target)
    print("build_frames:", wheel)
    return 0


if __name__ == "__main__":
    sys.exit(main())
