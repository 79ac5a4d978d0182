"""The exact Python wheels the extension bundles: the one list the manifest must match.

Blender installs an extension's wheels into ONE site-packages shared by all extensions,
on top of the numpy Blender itself ships, so numpy is never bundled.  Every wheel below
must therefore import against each numpy a supported Blender brings:

=================  ======  ======  ===================================================
Blender            Python  numpy   source
=================  ======  ======  ===================================================
4.2 LTS            3.11    1.24.3  Blender's build_files/.../versions.cmake (3.11.9)
4.5 LTS, 5.0       3.11    1.26.4  versions.cmake; bpy 4.5/5.0 require numpy>=1.26,<2
5.1 and newer      3.13    2.x     VFX platform 2026
Debian's 4.3       3.13    2.2.4   measured in /opt/real-blender (tests/real)
=================  ======  ======  ===================================================

Hence the versions (read from each wheel's METADATA ``Requires-Dist``):

- scipy 1.15.3 needs ``numpy>=1.23.5,<2.5``.  scipy 1.16+ need numpy>=1.25.2 and
  1.17 needs numpy>=1.26.4: they break Blender 4.2/4.3.  scipy's wheels are per Python
  version (cp311, cp313).
- opencv-contrib-python-headless 4.11.0.86 needs ``numpy>=1.23.5`` on Python 3.11 and is
  built against numpy 2 (so it runs on 1.x and 2.x); one abi3 wheel per platform.
- casadi 3.8.2 declares bare ``numpy``; one cp311-abi3 wheel per platform serves 3.11+.

Platform floors: Linux glibc 2.28 (casadi's manylinux_2_28; Blender 4.2 needs 2.28 too),
macOS 13 on Apple silicon (opencv-contrib 4.11's arm64 wheel).

One wheel is not downloaded but built here: ``videomocap_frames`` (Linux only), the
interpolation's frame Functions compiled to C (``tools/build_frames.py``; it needs no
numpy and runs on any Python 3).

``tools/build.py`` downloads exactly these files with ``pip download --no-deps
--only-binary=:all:`` and refuses to build when a download or the manifest differs.
"""

PACKAGES = {
    "scipy": "1.15.3",
    "opencv-contrib-python-headless": "4.11.0.86",
    "casadi": "3.8.2",
}

# Blender platform -> the pip ``--platform`` tags to accept, best first.  pip does not
# widen a manylinux_2_28 request to older glibc tags, so they are listed.
PIP_PLATFORMS = {
    "linux-x64": ("manylinux_2_28_x86_64", "manylinux_2_17_x86_64", "manylinux2014_x86_64"),
    "windows-x64": ("win_amd64",),
    # pip widens a macOS tag to older macOS versions by itself.
    "macos-arm64": ("macosx_13_0_arm64",),
}

PYTHONS = ("3.11", "3.13")

# built by tools/build_frames.py, never downloaded: C code, no Python ABI, glibc 2.28 like
# casadi's wheel
FRAMES = "videomocap-frames"
FRAMES_WHEEL = "videomocap_frames-0.1.0-py3-none-manylinux_2_28_x86_64.whl"
BUILT_HERE = (FRAMES,)

# (package, python it was downloaded for, Blender platform, file name).  An abi3 wheel is
# listed once, under the oldest Python it serves.
WHEELS = (
    ("scipy", "3.11", "linux-x64",
     "scipy-1.15.3-cp311-cp311-manylinux_2_17_x86_64.manylinux2014_x86_64.whl"),
    ("scipy", "3.13", "linux-x64",
     "scipy-1.15.3-cp313-cp313-manylinux_2_17_x86_64.manylinux2014_x86_64.whl"),
    ("opencv-contrib-python-headless", "3.11", "linux-x64",
     "opencv_contrib_python_headless-4.11.0.86-cp37-abi3-manylinux_2_17_x86_64.manylinux2014_x86_64.whl"),
    ("casadi", "3.11", "linux-x64",
     "casadi-3.8.2-cp311-abi3-manylinux_2_28_x86_64.whl"),
    (FRAMES, "3.11", "linux-x64", FRAMES_WHEEL),

    ("scipy", "3.11", "windows-x64", "scipy-1.15.3-cp311-cp311-win_amd64.whl"),
    ("scipy", "3.13", "windows-x64", "scipy-1.15.3-cp313-cp313-win_amd64.whl"),
    ("opencv-contrib-python-headless", "3.11", "windows-x64",
     "opencv_contrib_python_headless-4.11.0.86-cp37-abi3-win_amd64.whl"),
    ("casadi", "3.11", "windows-x64", "casadi-3.8.2-cp311-abi3-win_amd64.whl"),

    ("scipy", "3.11", "macos-arm64", "scipy-1.15.3-cp311-cp311-macosx_12_0_arm64.whl"),
    ("scipy", "3.13", "macos-arm64", "scipy-1.15.3-cp313-cp313-macosx_12_0_arm64.whl"),
    ("opencv-contrib-python-headless", "3.11", "macos-arm64",
     "opencv_contrib_python_headless-4.11.0.86-cp37-abi3-macosx_13_0_arm64.whl"),
    ("casadi", "3.11", "macos-arm64", "casadi-3.8.2-cp311-abi3-macosx_11_0_arm64.whl"),
)

# The numpy versions each wheel must accept, by the Python it is installed into: what the
# Blender builds above bring.  tools/build.py checks every wheel's Requires-Dist on numpy.
BLENDER_NUMPY = {
    "3.11": ("1.24.3", "1.26.4"),
    "3.13": ("2.2.4",),
}

WHEEL_DIR = "wheels"


def manifest_paths():
    """The ``wheels`` list the manifest must hold, in this order."""
    return ["./{}/{}".format(WHEEL_DIR, name) for _, _, _, name in WHEELS]


def wheels_for(platform):
    """File names of the wheels bundled in ``platform``'s zip."""
    return [name for _, _, plat, name in WHEELS if plat == platform]
