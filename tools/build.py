"""Build the VideoMocap extension zips: ``make build`` (all platforms) or
``make build PLATFORM=linux-x64``.

Steps, each failing loudly:

1. the manifest's ``platforms`` and ``wheels`` equal tools/wheels.py, and no wheel is numpy;
2. the wheels are downloaded into wheels/ with ``pip download --no-deps
   --only-binary=:all: --python-version X --platform P`` (a file already there is kept),
   and every download has exactly the expected file name; for the Linux zip the frame
   Functions' wheel is compiled (``tools/build_frames.py``; kept while the sources match);
3. every wheel's ``Requires-Dist`` on numpy accepts the numpy of each Blender it serves;
4. Blender's own extension tool (``blender_ext.py``, shipped inside the bpy module) builds
   one zip per platform into dist/ (``build --split-platforms``) with Blender's tag list;
5. ``blender_ext.py validate`` passes on each zip, and the zip's listing holds the add-on,
   the platform's wheels and nothing of the development tree (tests, docs, tools, ...).

Run with the project's venv: ``.venv/bin/python tools/build.py [--platform P] [--check]``.
``--check`` does step 1 only (no network, no build).
"""

import argparse
import importlib.util
import os
import shutil
import subprocess
import sys
import tempfile
import tomllib
import zipfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tools"))

import build_frames  # noqa: E402  (tools/build_frames.py)
import wheels  # noqa: E402  (tools/wheels.py, found through the path set above)

DIST = ROOT / "dist"

# Top-level entries of the repository that must never be in a zip.
FORBIDDEN_TOP = {
    "tests", "docs", "benchmarks", "tools", "out", "dist", ".ci", ".git",
    "Makefile", ".gitignore", ".blender-user", ".pytest_cache",
}
FORBIDDEN_SUFFIXES = (".md", ".pyc", ".blend1", ".zip")
# Entries the add-on needs at run time.
REQUIRED = ("blender_manifest.toml", "__init__.py", "videomocap_addon/__init__.py",
            "solvers/__init__.py")


class BuildError(Exception):
    """A step failed; the message says what and how to fix it."""


def say(msg):
    print("build:", msg, flush=True)


def load_manifest():
    with open(ROOT / "blender_manifest.toml", "rb") as fh:
        return tomllib.load(fh)


def check_manifest(manifest):
    """Step 1: the manifest's wheel and platform lists are the ones of tools/wheels.py."""
    expected = wheels.manifest_paths()
    got = manifest.get("wheels", [])
    if got != expected:
        missing = [w for w in expected if w not in got]
        extra = [w for w in got if w not in expected]
        raise BuildError(
            "blender_manifest.toml `wheels` differs from tools/wheels.py "
            "(missing: {}; unexpected: {}); copy the list from tools/wheels.py".format(
                missing or "none", extra or "none"))
    if manifest.get("platforms") != list(wheels.PIP_PLATFORMS):
        raise BuildError("blender_manifest.toml `platforms` must be {} (tools/wheels.py)".format(
            list(wheels.PIP_PLATFORMS)))
    for path in got:
        if os.path.basename(path).lower().startswith("numpy-"):
            raise BuildError("{}: never bundle numpy, Blender ships its own".format(path))
    for _, _, platform, name in wheels.WHEELS:
        if platform not in wheels.PIP_PLATFORMS:
            raise BuildError("tools/wheels.py: {} names unknown platform {}".format(name, platform))
    say("manifest lists the {} wheels of tools/wheels.py for {}".format(
        len(got), ", ".join(wheels.PIP_PLATFORMS)))


def download(platforms):
    """Step 2: fetch the missing wheels of ``platforms`` into wheels/."""
    dest = ROOT / wheels.WHEEL_DIR
    dest.mkdir(exist_ok=True)
    for package, python, platform, name in wheels.WHEELS:
        if platform not in platforms or package in wheels.BUILT_HERE:
            continue
        if (dest / name).is_file() and zipfile.is_zipfile(dest / name):
            continue
        version = wheels.PACKAGES[package]
        say("downloading {}=={} for Python {} on {}".format(package, version, python, platform))
        with tempfile.TemporaryDirectory(dir=dest) as tmp:
            cmd = [sys.executable, "-m", "pip", "download", "--quiet", "--no-deps",
                   "--only-binary=:all:", "--python-version", python, "--dest", tmp]
            for tag in wheels.PIP_PLATFORMS[platform]:
                cmd += ["--platform", tag]
            cmd.append("{}=={}".format(package, version))
            if subprocess.run(cmd).returncode != 0:
                raise BuildError("pip download of {}=={} for Python {} on {} failed".format(
                    package, version, python, platform))
            got = os.listdir(tmp)
            if got != [name]:
                raise BuildError(
                    "pip download gave {} where tools/wheels.py expects {}: update "
                    "tools/wheels.py and the manifest together".format(got, name))
            shutil.move(os.path.join(tmp, name), dest / name)


def wheel_metadata(path):
    with zipfile.ZipFile(path) as zf:
        meta = [n for n in zf.namelist() if n.endswith(".dist-info/METADATA")]
        if len(meta) != 1:
            raise BuildError("{}: no single .dist-info/METADATA".format(path.name))
        return zf.read(meta[0]).decode("utf-8")


def check_numpy_requirements(platforms):
    """Step 3: each wheel accepts the numpy of every Blender that installs it."""
    from packaging.requirements import Requirement
    from packaging.version import Version

    system = {"linux-x64": "Linux", "windows-x64": "Windows", "macos-arm64": "Darwin"}
    machine = {"linux-x64": "x86_64", "windows-x64": "AMD64", "macos-arm64": "arm64"}
    for package, python, platform, name in wheels.WHEELS:
        if platform not in platforms:
            continue
        # An abi3 wheel listed under 3.11 is also installed by Blender's 3.13.
        pythons = [python] if "-abi3-" not in name else [
            p for p in wheels.PYTHONS if Version(p) >= Version(python)]
        text = wheel_metadata(ROOT / wheels.WHEEL_DIR / name)
        reqs = [Requirement(line.split(":", 1)[1].strip())
                for line in text.splitlines() if line.startswith("Requires-Dist:")]
        for py in pythons:
            env = {"python_version": py, "python_full_version": py + ".0",
                   "platform_system": system[platform], "platform_machine": machine[platform],
                   "sys_platform": {"Linux": "linux", "Windows": "win32",
                                    "Darwin": "darwin"}[system[platform]],
                   "extra": ""}
            for req in reqs:
                if req.marker is not None and not req.marker.evaluate(env):
                    continue
                if req.name == "numpy":
                    for np_version in wheels.BLENDER_NUMPY[py]:
                        if not req.specifier.contains(np_version, prereleases=True):
                            raise BuildError(
                                "{} requires {} but Blender's Python {} ships numpy {}".format(
                                    name, req, py, np_version))
                else:
                    raise BuildError("{} depends on {}, which is not bundled".format(name, req))
    say("every wheel accepts numpy {} (Python 3.11) and {} (Python 3.13)".format(
        " and ".join(wheels.BLENDER_NUMPY["3.11"]), " and ".join(wheels.BLENDER_NUMPY["3.13"])))


def blender_ext_paths():
    """Blender's extension tool and tag list, inside the installed bpy module."""
    spec = importlib.util.find_spec("bpy")
    if spec is None or not spec.submodule_search_locations:
        raise BuildError("the bpy module is missing: run with the project's venv "
                         "(.venv/bin/python tools/build.py, or `make build`)")
    bpy_dir = Path(list(spec.submodule_search_locations)[0])
    tools = sorted(bpy_dir.glob("*/scripts/addons_core/bl_pkg/cli/blender_ext.py"))
    if len(tools) != 1:
        raise BuildError("expected one blender_ext.py under {}, found {}".format(bpy_dir, tools))
    tool = tools[0]
    tags = tool.parents[3] / "modules" / "_bpy_internal" / "extensions" / "tags.py"
    if not tags.is_file():
        raise BuildError("Blender's tag list {} is missing".format(tags))
    return tool, tags


def run_build(tool, tags, platforms):
    """Step 4: Blender's ``build --split-platforms``, limited to ``platforms``."""
    spec = importlib.util.spec_from_file_location("blender_ext", tool)
    blender_ext = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(blender_ext)
    split = blender_ext.build_paths_filter_by_platform

    # The tool builds every platform of the manifest; to build fewer (and need fewer wheels)
    # restrict the platforms it iterates, leaving the zips byte-for-byte what a full build gives.
    def only_selected(build_paths, wheel_range, manifest_platforms):
        return split(build_paths, wheel_range,
                     tuple(p for p in manifest_platforms if p in platforms))

    blender_ext.build_paths_filter_by_platform = only_selected
    DIST.mkdir(exist_ok=True)
    rc = blender_ext.main(["build", "--source-dir", str(ROOT), "--output-dir", str(DIST),
                           "--split-platforms", "--valid-tags", str(tags)], args_internal=False)
    if rc != 0:
        raise BuildError("blender_ext.py build failed (exit {})".format(rc))


def zip_path(manifest, platform):
    return DIST / "{}-{}-{}.zip".format(manifest["id"], manifest["version"],
                                        platform.replace("-", "_"))


def check_zip(tool, tags, manifest, platform):
    """Step 5: validate the zip with Blender's tool and inspect its listing."""
    path = zip_path(manifest, platform)
    rc = subprocess.run([sys.executable, str(tool), "validate", "--valid-tags", str(tags),
                         str(path)]).returncode
    if rc != 0:
        raise BuildError("blender_ext.py validate rejected {}".format(path.name))

    with zipfile.ZipFile(path) as zf:
        infos = zf.infolist()
        names = [i.filename for i in infos]
        inner = zf.read("blender_manifest.toml").decode("utf-8")
    bad = [n for n in names
           if n.split("/", 1)[0] in FORBIDDEN_TOP or n.endswith(FORBIDDEN_SUFFIXES)
           or "__pycache__/" in n or n.startswith("requirements")
           or any(part.startswith(".venv") for part in n.split("/"))]
    if bad:
        raise BuildError("{} holds development files: {}; extend [build] "
                         "paths_exclude_pattern".format(path.name, bad[:10]))
    missing = [n for n in REQUIRED if n not in names]
    if missing:
        raise BuildError("{} lacks {}".format(path.name, missing))
    packed = sorted(n.split("/", 1)[1] for n in names if n.startswith(wheels.WHEEL_DIR + "/"))
    if packed != sorted(wheels.wheels_for(platform)):
        raise BuildError("{} holds wheels {}, expected {}".format(
            path.name, packed, sorted(wheels.wheels_for(platform))))
    generated = tomllib.loads(inner)["build"]["generated"]
    if generated["platforms"] != [platform]:
        raise BuildError("{}: generated platforms {}".format(path.name, generated["platforms"]))

    by_top = {}
    for info in infos:
        top = info.filename.split("/", 1)[0] if "/" in info.filename else info.filename
        n, size = by_top.get(top, (0, 0))
        by_top[top] = (n + 1, size + info.compress_size)
    say("{}: {:.1f} MB, {} files".format(path.name, path.stat().st_size / 1e6, len(names)))
    for top, (n, size) in sorted(by_top.items()):
        say("    {:<24} {:>4} files {:>9.1f} kB".format(top, n, size / 1e3))
    return path


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--platform", action="append", choices=list(wheels.PIP_PLATFORMS),
                        help="build only this platform (repeatable); default: all")
    parser.add_argument("--check", action="store_true",
                        help="only check the manifest against tools/wheels.py")
    args = parser.parse_args(argv)
    platforms = tuple(args.platform or wheels.PIP_PLATFORMS)
    try:
        manifest = load_manifest()
        check_manifest(manifest)
        if args.check:
            return 0
        tool, tags = blender_ext_paths()
        download(platforms)
        if "linux-x64" in platforms:
            try:
                build_frames.ensure_wheel(ROOT / wheels.WHEEL_DIR / wheels.FRAMES_WHEEL, say=say)
            except build_frames.FramesError as ex:
                raise BuildError(str(ex)) from None
        check_numpy_requirements(platforms)
        run_build(tool, tags, platforms)
        for platform in platforms:
            check_zip(tool, tags, manifest, platform)
    except BuildError as ex:
        print("build: FAILED:", ex, file=sys.stderr)
        return 1
    say("done")
    return 0


if __name__ == "__main__":
    sys.exit(main())
