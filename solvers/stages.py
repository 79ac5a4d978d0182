"""Registry of the solver stages and their calling convention.

The command line (and the add-on's runner) finds each stage here by name, so
that a stage can be built, replaced or absent without touching the caller.

Calling convention
------------------
Every stage function takes the parsed documents and a :class:`solvers.log.Log`:

``track(capture, log) -> Capture``
    Returns a new capture: the input's annotations unchanged plus ``"track"``
    observations of ``track_points`` between keyframes (old ``"track"``
    observations may be replaced).  The video has already been checked with
    :func:`solvers.formats.validate_video`.
``keyframes(capture, log) -> Result``
    Poses, bone lengths and camera at the keyframes (paper §4); ``frames`` are
    the keyframes.
``interpolation(capture, keyframe_result, log) -> Result``
    Physically based motion over every frame from the first to the last
    keyframe (paper §5), starting from ``keyframe_result``.
``interpolation(capture, None, log, warm_start=previous, frames=(lo, hi), refit_keys=()) -> Result``
    Refinement (paper §5.3, ``reconstruct --from``): only the segments
    overlapping frames ``lo..hi`` re-solved from the ``previous`` result
    (its bone lengths, camera and key poses held); every other frame as in
    ``previous``.  Bad ``frames`` or an unusable ``previous`` raise a
    ``ValueError`` with a ``field`` attribute (``"frames"`` or
    ``"previous"``): exit 2 naming ``--frames`` or ``--from``.

A stage reports progress with ``log.progress(fraction, text)``, polls
``log.cancelled()`` (or calls ``log.check_cancelled()``, which raises
:class:`solvers.log.Cancelled`) and records messages with
``log.info/warning/error``.  It never prints, never edits its input, and
never writes files.  It signals failure by

- raising :class:`solvers.errors.SolveError` with a one-line reason
  (command line: exit 1), or
- returning a result whose ``diagnostics["status"]`` is not ``"converged"``
  for some actor (exit 1; ``diagnostics["message"]`` says why), or
- raising :class:`solvers.formats.DocumentError` naming a field of the input
  it cannot use (exit 2).

Nothing is written unless the stage succeeded.
"""

import importlib

__all__ = ["STAGES", "StageNotBuilt", "resolve", "get_stage", "is_built"]

STAGES = {
    "track": "solvers.tracking.pipeline:track_capture",
    "keyframes": "solvers.keyframes.pipeline:solve_keyframes",
    "interpolation": "solvers.interpolation.pipeline:interpolate",
}


class StageNotBuilt(LookupError):
    """The stage's module or function does not exist (yet)."""


def resolve(target, name="stage"):
    """Return the function an import path such as ``"pkg.module:function"`` names.

    Parameters
    ----------
    target : str or callable
        ``"module:function"``; a callable is returned as is (tests, scripts).
    name : str
        Stage name for the message.

    Raises
    ------
    StageNotBuilt
        The module (or a package above it) does not exist, or has no such
        function.  An import error raised *inside* an existing module (a
        missing dependency, a bug) propagates unchanged.
    """
    if callable(target):
        return target
    module_name, sep, attr = str(target).partition(":")
    if not sep or not module_name or not attr:
        raise ValueError(f"stage {name!r}: import path must look like 'package.module:function', got {target!r}")
    try:
        module = importlib.import_module(module_name)
    except ModuleNotFoundError as e:
        missing = e.name or ""
        if missing and (module_name == missing or module_name.startswith(missing + ".")):
            raise StageNotBuilt(f"stage {name!r} is not built yet ({module_name} does not exist)") from None
        raise
    fn = getattr(module, attr, None)
    if fn is None or not callable(fn):
        raise StageNotBuilt(f"stage {name!r} is not built yet ({module_name} has no function {attr})")
    return fn


def get_stage(name, registry=None):
    """Return the function of stage ``name``.

    Parameters
    ----------
    name : str
        ``"track"``, ``"keyframes"`` or ``"interpolation"``.
    registry : dict, optional
        Stage name -> import path or callable; defaults to :data:`STAGES`.

    Raises
    ------
    KeyError
        Unknown stage name.
    StageNotBuilt
        See :func:`resolve`.
    """
    registry = STAGES if registry is None else registry
    if name not in registry:
        raise KeyError(f"unknown stage {name!r}; stages: {', '.join(registry)}")
    return resolve(registry[name], name)


def is_built(name, registry=None):
    """Return True when stage ``name`` can be loaded (imports its module)."""
    try:
        get_stage(name, registry)
    except StageNotBuilt:
        return False
    return True
