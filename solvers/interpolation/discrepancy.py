"""Loosen the smoothness of a segment that the images say is over-smoothed.

The acceleration weight (``Settings.accel_weight``) is one number for every
motion, but a fast one needs less smoothing than a slow one: between the two
keyframes a stride apart of the DeepMimic run (table 1) the solution at the
default weight reprojects 4.3 px from 2 px tracks, the legs' swing flattened,
8.0 cm from the recording.  A converged fit should reproject about as far as
the pixel noise; one that stays well above it, with physics satisfied, is held
back by the smoothness (the discrepancy principle of regularisation: choose the
weight so that the residual matches the noise).

:func:`loosen_over_smoothed` solves such a segment again with the acceleration
weight divided by ``LOOSEN_DIVISOR``, warm from its solution (the re-solve's
IPOPT options, ``resolve.WARM_IPOPT``: 10-12 iterations, the same optimum as from
the images' start within 0.01 cm), and keeps it when it converged and
reprojects at most ``MIN_GAIN`` as far; a segment already solved at that weight or
lighter (the relaxed pass's, ``relax.py``) is left as it is.  One step: a second one (/ 25) brought
the run 5.89 -> 5.32 cm but its contact slide 0.95 -> 1.24 mm (target 1).  The
weight a segment was solved with is kept in its ``stats["accel_weight"]`` (the
result's ``diagnostics.segments[*].accel_weight``), so that a re-solve of it
(``resolve.py``) uses it again.

Measured: docs/design/interpolation.md, "Over-smoothed segments".
"""

from dataclasses import replace

import numpy as np

__all__ = ["loosen_over_smoothed", "segment_accel_weights", "weight_within", "LOOSEN_DIVISOR", "MIN_GAIN"]

LOOSEN_DIVISOR = 5.0      # measured on the run: 3 -> 6.36 cm, 5 -> 5.89, 10 -> 5.49 (slide 1.07 mm)
MIN_GAIN = 0.9            # a loosened solution must reproject at most 0.9 x as far


def loosen_over_smoothed(prob, solutions, log, physics=True):
    """Solve again, with less smoothing, the converged segments far from their images.

    Parameters
    ----------
    prob : ActorProblem
    solutions : list of SegmentSolution
        One per segment of ``prob`` (other lists, e.g. the pieces of a split
        flight, are returned as they are).
    log : Log
        Info messages; polled for cancellation.
    physics : bool

    Returns
    -------
    list of SegmentSolution
        ``solutions`` with the loosened segments replaced.

    Raises
    ------
    Cancelled
        The user cancelled.
    """
    from ..log import Cancelled
    from .init import _reprojection_px
    from .resolve import WARM_IPOPT
    from .transcription import solve_segment
    s = prob.settings
    factor = float(s.loosen_px_factor)
    if not factor or not s.image_weight > 0 or not s.accel_weight > 0 or len(solutions) != prob.n_segments:
        return solutions
    limit = factor * float(s.noise_px)
    w = float(s.accel_weight) / LOOSEN_DIVISOR
    loose = replace(prob, settings=replace(s, accel_weight=w))
    out = list(solutions)
    for i, sol in enumerate(solutions):
        if sol.status != "converged" or prob.segment_frames(i) != (int(sol.frames[0]), int(sol.frames[-1])):
            continue
        if float(sol.stats.get("accel_weight", s.accel_weight)) <= w:
            continue          # already as light (the relaxed pass's weight, relax.py)
        px = _reprojection_px(prob, sol)
        if px <= limit:
            continue
        log.check_cancelled()
        log.progress(1.0, f"frames {sol.frames[0]}..{sol.frames[-1]}: {px:.1f} px from the images; "
                          "solving again with less smoothing")
        other = solve_segment(loose, loose.segment(i), cancel=log.cancelled, physics=physics, x_init=sol.x,
                              ipopt_options=dict(WARM_IPOPT))
        if other.status == "cancelled":
            raise Cancelled("cancelled by the user")
        o_px = _reprojection_px(prob, other) if other.status == "converged" else float("nan")
        tried = {"accel_weight": w, "status": other.status, "reprojection_px": o_px,
                 "iterations": int(other.iterations), "seconds": round(float(other.seconds), 3)}
        if not (other.status == "converged" and o_px <= MIN_GAIN * px):
            sol.stats["loosened"] = {"kept": False, "reprojection_px": px, "tried": tried}
            sol.seconds += other.seconds
            continue
        other.stats["accel_weight"] = w
        other.stats["loosened"] = {"kept": True, "reprojection_px_before": px, "tried": tried}
        other.seconds += sol.seconds
        other.iterations += sol.iterations
        out[i] = other
        log.info(f"frames {sol.frames[0]}..{sol.frames[-1]}: {px:.1f} px from the images at the default "
                 f"smoothness ({limit:.1f} px allowed); solved again with acceleration weight {w:g}: "
                 f"{o_px:.1f} px")
    return out


def segment_accel_weights(segments, default):
    """``{(first, last): accel_weight}`` of a result's ``diagnostics["segments"]`` solved at
    another weight than ``default`` (loosened, or relaxed: ``relax.py``)."""
    out = {}
    for d in segments or ():
        if not isinstance(d, dict):
            continue
        w, fr = d.get("accel_weight"), d.get("frames")
        number = isinstance(w, (int, float)) and not isinstance(w, bool)
        if number and np.isfinite(w) and w > 0 and w != default and isinstance(fr, list) and len(fr) == 2:
            out[(int(fr[0]), int(fr[1]))] = float(w)
    return out


def weight_within(weights, frames):
    """The weight of ``weights`` (as :func:`segment_accel_weights`) for the segment ``frames``
    ``(first, last)``: its own, else that of a previous segment holding it (split by a new
    keyframe: its halves start in the same basin), else None."""
    if frames in weights:
        return weights[frames]
    a, b = frames
    return next((w for (lo, hi), w in weights.items() if lo <= a and b <= hi), None)
