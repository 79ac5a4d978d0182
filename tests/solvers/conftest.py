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
