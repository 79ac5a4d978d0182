"""Run small dense linear algebra on one BLAS thread: one mechanism for all stages.

The solvers factorise matrices of a few hundred rows many times; multithreaded
OpenBLAS is slower for these than one thread and, on a machine shared with
other work, catastrophically so.  Measured: a 320 x 320 Cholesky factorisation
took 0.5 s instead of 2 ms on two busy cores (keyframe stage); a 25-frame
interpolation segment took 1.5 s single-threaded against 3.2-4.6 s with
the default pool (IPOPT's MUMPS calls casadi's OpenBLAS;
docs/design/interpolation.md).

numpy, scipy and casadi each bundle their own OpenBLAS; the pools are resized
at run time through ctypes (environment variables would come too late, the
libraries being loaded already).  :func:`single_blas_thread` restores the
thread counts afterwards; :func:`single_threaded_blas` sets them for the rest
of the process (a solver worker).  Where no OpenBLAS is found (another BLAS,
another platform) both do nothing.
"""

import contextlib
import ctypes
import glob
import os
import sys
import threading

__all__ = ["single_blas_thread", "single_threaded_blas"]

_SYMBOLS = (
    ("openblas_get_num_threads64_", "openblas_set_num_threads64_"),
    ("scipy_openblas_get_num_threads64_", "scipy_openblas_set_num_threads64_"),
    ("scipy_openblas_get_num_threads", "scipy_openblas_set_num_threads"),
    ("openblas_get_num_threads", "openblas_set_num_threads"),
)
_lock = threading.Lock()
_controls = {}  # library file -> (get, put) or None
_single_scanned = False  # single_threaded_blas has looked for the libraries, with casadi loaded


def _library_files():
    files = set()
    maps = "/proc/self/maps"
    if os.path.exists(maps):
        try:
            with open(maps) as f:
                for line in f:
                    path = line.split()[-1] if "/" in line else ""
                    if "openblas" in os.path.basename(path).lower():
                        files.add(path)
        except OSError:
            pass
    for name in ("numpy", "scipy"):
        mod = sys.modules.get(name)
        if mod is None or not getattr(mod, "__file__", None):
            continue
        root = os.path.dirname(os.path.dirname(mod.__file__))
        for pattern in (f"{name}.libs/*openblas*", f"{name}/.dylibs/*openblas*"):
            files.update(glob.glob(os.path.join(root, pattern)))
    casadi = sys.modules.get("casadi")
    if casadi is not None and getattr(casadi, "__file__", None):
        files.update(glob.glob(os.path.join(os.path.dirname(casadi.__file__),
                                            "libcasadi-tp-openblas.so*")))
    return sorted(files)


def _controls_for(path):
    try:
        lib = ctypes.CDLL(path)
    except OSError:
        return None
    for get_name, set_name in _SYMBOLS:
        get = getattr(lib, get_name, None)
        put = getattr(lib, set_name, None)
        if get is not None and put is not None:
            get.restype = ctypes.c_int
            put.argtypes = [ctypes.c_int]
            return get, put
    return None


def _controls_once():
    """(get, put) of every OpenBLAS loaded or bundled now (looked up once per file).

    The list is refreshed on each call: casadi's OpenBLAS may arrive after the
    first stage ran.  Call with ``_lock`` held.
    """
    import numpy  # noqa: F401  (load the libraries first)
    import scipy.linalg  # noqa: F401
    for path in _library_files():
        if path not in _controls:
            _controls[path] = _controls_for(path)
    return [c for c in _controls.values() if c is not None]


def single_threaded_blas():
    """Set every OpenBLAS pool found to one thread for the rest of the process.

    Looks for the libraries until a look was made with casadi imported (casadi brings
    its own OpenBLAS; numpy's and scipy's are loaded by every look); after that it sets
    the pools found again without looking (reading ``/proc/self/maps`` took 1-4 ms, for
    each interpolation segment).  Never raises.
    """
    global _single_scanned
    with _lock:
        if not _single_scanned:
            controls = _controls_once()
            _single_scanned = "casadi" in sys.modules
        else:
            controls = [c for c in _controls.values() if c is not None]
        for _get, put in controls:
            try:
                put(1)
            except (OSError, ValueError):
                pass


@contextlib.contextmanager
def single_blas_thread():
    """Context in which the OpenBLAS pools use one thread."""
    with _lock:
        saved = []
        for get, put in _controls_once():
            try:
                saved.append((put, int(get())))
                put(1)
            except (OSError, ValueError):
                pass
    try:
        yield
    finally:
        with _lock:
            for put, n in saved:
                try:
                    put(n)
                except (OSError, ValueError):
                    pass
