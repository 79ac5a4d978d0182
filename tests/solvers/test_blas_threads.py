"""The OpenBLAS pools set to one thread, and the repeated call that does not look again."""

from solvers import blas_threads


def test_single_threaded_blas_reuses_the_pools(monkeypatch):
    import casadi  # noqa: F401  (its OpenBLAS is among those found)
    monkeypatch.setattr(blas_threads, "_single_scanned", False)
    blas_threads.single_threaded_blas()
    found = [c for c in blas_threads._controls.values() if c is not None]
    assert found                                  # numpy bundles one
    for get, put in found:
        put(2)

    def no_scan():
        raise AssertionError("looked for the libraries again")

    monkeypatch.setattr(blas_threads, "_library_files", no_scan)
    blas_threads.single_threaded_blas()
    assert all(get() == 1 for get, _ in found)


def test_single_threaded_blas_looks_the_first_time(monkeypatch):
    import casadi  # noqa: F401
    monkeypatch.setattr(blas_threads, "_single_scanned", False)
    calls = []
    real = blas_threads._library_files
    monkeypatch.setattr(blas_threads, "_library_files", lambda: calls.append(1) or real())
    blas_threads.single_threaded_blas()
    blas_threads.single_threaded_blas()
    assert calls == [1]


def test_single_threaded_blas_looks_again_once_casadi_is_loaded(monkeypatch):
    """A look before casadi was imported does not count: its OpenBLAS comes later."""
    import sys
    monkeypatch.setattr(blas_threads, "_single_scanned", False)
    calls = []
    real = blas_threads._library_files
    monkeypatch.setattr(blas_threads, "_library_files", lambda: calls.append(1) or real())
    casadi = sys.modules.pop("casadi", None)
    try:
        blas_threads.single_threaded_blas()
        assert blas_threads._single_scanned is False
    finally:
        if casadi is not None:
            sys.modules["casadi"] = casadi
    import casadi as _  # noqa: F401
    blas_threads.single_threaded_blas()
    blas_threads.single_threaded_blas()
    assert calls == [1, 1]
