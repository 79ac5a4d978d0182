"""How long a bone of random direction looks: the foreshortening density.

A bone of length ``l`` with a uniformly random direction shows, across the
line of sight, the fraction ``rho = cos(elevation)`` of its length, whose
density is

    g(rho) = rho / sqrt(1 - rho^2),   0 <= rho < 1:

nearly parallel bones are the likeliest.  Measured through image noise of
standard deviation ``s`` (in the same relative units), the density of the
measured ratio is ``g`` blurred by a Gaussian.  Its singular part
``(2 (1 - rho))^(-1/2)`` has a closed-form blur (a parabolic-cylinder
function); the rest, bounded, is left unblurred.  This density is the
likelihood the sign-free step and the depth search maximise: it peaks just
before the depth at which the least foreshortened bone would have to be
longer than it is, and it weighs every bone, not only that one.
"""

import numpy as np
from scipy.interpolate import CubicSpline
from scipy.special import pbdv

__all__ = ["log_density", "log_density_and_slopes"]

_A_FAR = 30.0        # beyond this many noise widths the asymptotic series (to 1/a^2) are used
_LOG_FLOOR = -50.0   # densities below e^-50 are clipped (robust to outliers)


def _phi_exact(a):
    """``log(e^(-a^2/4) D_{-1/2}(-a))``: the blur's shape in noise widths ``a = (1 - x) / s``."""
    a = np.asarray(a, float)
    out = np.empty_like(a)
    below = a > _A_FAR
    above = a < -_A_FAR
    mid = ~(below | above)
    ab = a[below]
    # e^(-a^2/4) D(-a) ~ sqrt(2) a^(-1/2) (1 + 3 / (8 a^2))
    out[below] = 0.5 * np.log(2.0) - 0.5 * np.log(ab) + np.log1p(0.375 / ab ** 2)
    aa = -a[above]
    out[above] = -0.5 * aa ** 2 - 0.5 * np.log(aa) + np.log1p(-0.375 / aa ** 2)
    am = a[mid]
    d, _ = pbdv(-0.5, -am)
    out[mid] = -0.25 * am ** 2 + np.log(np.maximum(d, 1e-300))
    return out


# pbdv is a scalar special function (about 1 us a call): tabulate it once
_A_GRID = np.linspace(-_A_FAR, _A_FAR, 6001)
_PHI = CubicSpline(_A_GRID, _phi_exact(_A_GRID))
_PHI_C = tuple(np.ascontiguousarray(c) for c in _PHI.c)      # (4, 6000): cubic .. constant
_PHI_STEP = (_A_GRID[-1] - _A_GRID[0]) / (len(_A_GRID) - 1)


def _phi_table(a):
    """``_PHI(a)`` for ``a`` within the grid, bit for bit, a quarter of the time.

    The grid is uniform, so the interval is found by a division (then moved
    to the one ``_PHI``'s search finds, ``x[i] <= a < x[i + 1]``, where the
    division rounds across a knot), and the cubic is evaluated as
    ``scipy.interpolate.PPoly`` does (powers by repeated products, constant
    term first).  NaN gives NaN.
    """
    n = len(_A_GRID) - 1
    # fmin/fmax send NaN into the grid (no cast of NaN; cheaper than errstate)
    i = np.fmax(np.fmin((a - _A_GRID[0]) * (1.0 / _PHI_STEP), n - 1), 0).astype(np.intp)
    i = i - (_A_GRID[i] > a)
    i = i + ((_A_GRID[i + 1] <= a) & (i < n - 1))
    s = a - _A_GRID[i]
    c3, c2, c1, c0 = _PHI_C
    s2 = s * s
    return ((c0[i] + c1[i] * s) + c2[i] * s2) + c3[i] * (s2 * s)


def _log_singular_blur(x, s):
    """log of the blur of ``(2 (1 - u))^(-1/2) [u < 1]`` by N(0, s^2), at x."""
    a = (1.0 - x) / s
    # C order whatever the inputs' (as the spline's output): a row sum of the
    # density (signs.depth_log_likelihood) adds in memory order
    phi = np.asarray(_phi_table(np.ascontiguousarray(np.clip(a, -_A_FAR, _A_FAR))))
    outside = ~(np.abs(a) <= _A_FAR)
    if outside.any():
        phi[outside] = _phi_exact(a[outside])      # the asymptotic forms outside
    return phi - np.log(2.0 * np.sqrt(s))


def log_density(x, s):
    """log of the noise-blurred foreshortening density at measured ratios ``x``.

    Parameters
    ----------
    x : ndarray
        Measured ratio of a bone's length across the line of sight to its
        length.
    s : ndarray or float
        Noise of that ratio (standard deviation), > 0.

    Returns
    -------
    ndarray
        Same shape as ``x``, clipped below at -50.
    """
    x = np.asarray(x, float)
    s = np.broadcast_to(np.asarray(s, float), x.shape)
    sing = np.exp(_log_singular_blur(x, s))
    u = np.clip(x, 0.0, 1.0 - 1e-12)
    # bounded remainder g - singular part, zero at u = 1
    rest = (u / np.sqrt(1.0 + u) - 1.0 / np.sqrt(2.0)) / np.sqrt(1.0 - u)
    dens = sing + np.where(x < 1.0, rest, 0.0)
    # below 0 the density vanishes (a bone seen with negative length is noise)
    dens = np.where(x < 0.0, sing * np.exp(-0.5 * (x / s) ** 2), dens)
    return np.maximum(np.log(np.maximum(dens, 1e-300)), _LOG_FLOOR)


def log_density_and_slopes(x, s, h=1e-5):
    """``log_density`` and its partial derivatives in ``x`` and in ``log s`` (central differences)."""
    x = np.asarray(x, float)
    s = np.broadcast_to(np.asarray(s, float), x.shape)
    f = log_density(x, s)
    hx = h * np.maximum(s, 1e-3)
    dx = (log_density(x + hx, s) - log_density(x - hx, s)) / (2 * hx)
    ds = (log_density(x, s * np.exp(h)) - log_density(x, s * np.exp(-h))) / (2 * h)
    return f, dx, ds
