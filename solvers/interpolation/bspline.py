"""Uniform cubic B-spline basis sampled at frames, with exact derivatives.

A degree-of-freedom trajectory over one segment is ``q(t) = B(t) @ c`` with
``c`` the control points; ``q'`` and ``q''`` use the differentiated basis, so the
dynamics sees the same accelerations the spline really has.
"""

from functools import lru_cache

import numpy as np


def knot_vector(n_frames, frames_per_control=1.0, breaks=()):
    """Clamped cubic knot vector over frames ``0..n_frames-1`` (units: frames).

    Parameters
    ----------
    n_frames : int
        Frames in the segment (>= 2).
    frames_per_control : float
        Spacing of the uniform interior knots (frames).
    breaks : sequence of float
        Times (frames, strictly inside the segment) where the acceleration may
        jump: each gets a double knot (the curve stays C1 there).  Contact
        changes go here: a foot landing or leaving the ground changes the
        acceleration at once.

    Returns
    -------
    ndarray
        Non-decreasing knots; ``len - 4`` controls.
    """
    if n_frames < 2:
        raise ValueError(f"n_frames: expected >= 2, got {n_frames}")
    T = float(n_frames - 1)
    m = max(1, int(np.ceil(T / float(frames_per_control) - 1e-9)))
    uniform = np.linspace(0.0, T, m + 1)[1:-1]
    knots = list(uniform)
    for b in sorted(set(float(b) for b in breaks)):
        if not 0.0 < b < T:
            continue
        have = sum(1 for k in knots if abs(k - b) < 1e-9)
        knots += [b] * max(0, 2 - have)
    knots = np.sort(np.array(knots, float))
    return np.concatenate([[0.0] * 4, knots, [T] * 4])


def basis_from_knots(knots, n_frames, dt):
    """Position, velocity and acceleration bases of a cubic spline at frames 0..n-1.

    Parameters
    ----------
    knots : ndarray
        From :func:`knot_vector` (units: frames).
    n_frames : int
    dt : float
        Time between frames (s).

    Returns
    -------
    B0, B1, B2 : ndarray, shape (n_frames, len(knots) - 4)
        Units 1, 1/s, 1/s^2.  At a double knot the acceleration is
        discontinuous; frames never sit on one (breaks are between frames).
        Read-only: they are shared by every segment of the same length
        (computed once per process; scipy's per-basis evaluation took
        about 6 ms of a segment's 0.07 s setup).
    """
    return _basis(tuple(float(k) for k in np.asarray(knots, float)), int(n_frames), float(dt))


@lru_cache(maxsize=256)
def _basis(knots, n_frames, dt):
    from scipy.interpolate import BSpline
    knots = np.asarray(knots, float)
    k = 3
    nc = len(knots) - k - 1
    s = np.arange(n_frames, dtype=float)
    out = []
    for d in range(3):
        B = np.empty((n_frames, nc))
        for j in range(nc):
            c = np.zeros(nc)
            c[j] = 1.0
            spl = BSpline(knots, c, k, extrapolate=False)
            B[:, j] = spl.derivative(d)(s) if d else spl(s)
        # the right end is included: scipy evaluates the closed interval there
        B = np.nan_to_num(B) / dt ** d
        B.flags.writeable = False
        out.append(B)
    return tuple(out)
