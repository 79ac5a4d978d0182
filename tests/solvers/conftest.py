"""Fixtures shared by the solver tests (no bpy)."""

import os

import pytest


@pytest.fixture(scope="module")
def private_function_cache(tmp_path_factory):
    """The built casadi Functions are cached on disk: keep a module's out of the home folder."""
    old = os.environ.get("VIDEOMOCAP_CACHE_DIR")
    os.environ["VIDEOMOCAP_CACHE_DIR"] = str(tmp_path_factory.mktemp("casadi"))
    yield
    if old is None:
        os.environ.pop("VIDEOMOCAP_CACHE_DIR", None)
    else:
        os.environ["VIDEOMOCAP_CACHE_DIR"] = old


@pytest.fixture
def shod_walker():
    """The generated walk (``procedural_walk(seed=3)``) in shoes 3 cm above the bare-foot soles."""
    import dataclasses

    from solvers import scenes

    m = scenes.procedural_walk(seed=3)
    P3 = m.points.copy()
    P3[..., 2] += 0.03
    return dataclasses.replace(m, points=P3, q=None, sole_heights={k: v + 0.03 for k, v in m.sole_heights.items()},
                               height_m=m.height_m + 0.03)
