"""The extension manifest and packaging rules, checked without building or downloading.

`make build` does the full job (downloads, builds, validates and lists each zip); these
checks guard the cheap part on every `make test`: a manifest Blender accepts, the exact
wheel list of tools/wheels.py, exclusions that keep the development tree out of the zips,
and a root ``__init__.py`` that imports nothing.
"""

import importlib.util
import subprocess
import sys
import textwrap
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


def load(name, path):
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


build = load("videomocap_tools_build", ROOT / "tools" / "build.py")
wheels = build.wheels


@pytest.fixture(scope="module")
def manifest():
    with open(ROOT / "blender_manifest.toml", "rb") as fh:
        return tomllib.load(fh)


@pytest.fixture(scope="module")
def blender_ext():
    tool, tags = build.blender_ext_paths()
    module = load("videomocap_blender_ext", tool)
    module.TOOL_PATH, module.TAGS_PATH = tool, tags
    return module


def test_blenders_validator_accepts_the_source_tree(blender_ext):
    result = subprocess.run(
        [sys.executable, str(blender_ext.TOOL_PATH), "validate",
         "--valid-tags", str(blender_ext.TAGS_PATH), str(ROOT)],
        capture_output=True, text=True)
    assert result.returncode == 0, result.stdout + result.stderr
    assert "Success" in result.stdout


def test_manifest_matches_the_wheel_list(manifest):
    build.check_manifest(manifest)  # raises BuildError naming the difference


def test_manifest_rejects_a_changed_wheel_list(manifest):
    changed = dict(manifest, wheels=manifest["wheels"][:-1] + ["./wheels/numpy-1.26.4-cp311-cp311-win_amd64.whl"])
    with pytest.raises(build.BuildError, match="differs from tools/wheels.py"):
        build.check_manifest(changed)


def test_project_rules(manifest):
    assert manifest["id"] == "videomocap"
    assert manifest["blender_version_min"] == "4.2.0"
    assert manifest["license"] == ["SPDX:GPL-3.0-or-later"]
    assert manifest["platforms"] == ["linux-x64", "windows-x64", "macos-arm64"]
    assert len(manifest["tagline"]) <= 64 and manifest["tagline"][-1].isalnum()
    for value in manifest["permissions"].values():
        assert not value.endswith(".")
    assert not any("numpy" in w.lower() for w in manifest["wheels"])


def test_each_platform_gets_scipy_for_both_pythons_and_one_abi3_wheel_each():
    for platform in wheels.PIP_PLATFORMS:
        names = wheels.wheels_for(platform)
        frames = [n for n in names if n.startswith("videomocap_frames-")]
        # the compiled frame Functions are built for Linux only (tools/build_frames.py)
        assert frames == ([wheels.FRAMES_WHEEL] if platform == "linux-x64" else [])
        names = [n for n in names if n not in frames]
        assert sorted(n.split("-")[0] for n in names) == [
            "casadi", "opencv_contrib_python_headless", "scipy", "scipy"]
        scipy_tags = sorted(n.split("-")[2] for n in names if n.startswith("scipy-"))
        assert scipy_tags == ["cp311", "cp313"]
        assert all("-abi3-" in n for n in names if not n.startswith("scipy-"))


def test_the_frames_wheel_is_named_for_the_extension_version_and_blenders_linux(manifest, blender_ext):
    name, version, py, abi, plat = wheels.FRAMES_WHEEL[:-len(".whl")].split("-")
    assert (name, version, py, abi) == ("videomocap_frames", manifest["version"], "py3", "none")
    assert blender_ext.blender_platforms_from_wheel_platform(plat) == ["linux-x64"]


@pytest.mark.parametrize("path, excluded", [
    ("__init__.py", False),
    ("blender_manifest.toml", False),
    ("solvers/", False),
    ("solvers/names.py", False),
    ("videomocap_addon/", False),
    ("videomocap_addon/operators/", False),
    ("tests/", True),
    ("docs/", True),
    ("benchmarks/", True),
    ("tools/", True),
    ("out/", True),
    ("dist/", True),
    ("wheels/", True),
    ("local/", True),
    ("local/cmu_samples/", True),
    (".ci/", True),
    (".venv/", True),
    (".venv-compat/", True),
    (".blender-user/", True),
    ("Makefile", True),
    ("requirements-dev.txt", True),
    ("README.md", True),
    ("solvers/__pycache__/", True),
    ("videomocap-0.1.0.zip", True),
    ("scene.blend1", True),
    (".gitignore", True),
])
def test_paths_exclude_pattern(manifest, blender_ext, path, excluded):
    match = blender_ext.PathPatternMatch(manifest["build"]["paths_exclude_pattern"])
    assert match.test_path(path) is excluded


def test_root_init_imports_nothing():
    code = textwrap.dedent("""
        import importlib.util, sys
        spec = importlib.util.spec_from_file_location(
            "videomocap", sys.argv[1], submodule_search_locations=[sys.argv[2]])
        module = importlib.util.module_from_spec(spec)
        sys.modules["videomocap"] = module
        spec.loader.exec_module(module)
        loaded = sorted(m for m in sys.modules
                        if m.split(".")[0] in {"bpy", "numpy", "scipy", "cv2", "casadi"}
                        or m.startswith("videomocap."))
        assert callable(module.register) and callable(module.unregister)
        print(loaded)
    """)
    result = subprocess.run([sys.executable, "-c", code, str(ROOT / "__init__.py"), str(ROOT)],
                            capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == "[]"
