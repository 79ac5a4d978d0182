"""The focal length of a static camera from lines marked in the scene.

The keyframes' joints do not tell a static camera's focal length: the view of
a person a few metres away is nearly orthographic, and the focal length and
the depth trade off (docs/design/keyframes.md, "Session 11").  The scene
often does: floor tiles, a court's markings, a wall's edges.  Lines that are
parallel in the world meet in the image at the vanishing point of their
direction; for two perpendicular directions with vanishing points ``v1`` and
``v2`` (pixels, relative to the principal point ``c``) the pinhole camera has

    f^2 = -(v1 - c) . (v2 - c)

(the rays ``(v - c, f)`` of perpendicular directions are perpendicular).  Each
vanishing point is the least-squares meeting point of its lines (the smallest
singular vector of their normalised homogeneous equations, which also
represents a point at infinity); the uncertainty of ``f`` comes from moving
every endpoint by ``sigma_px``.  When both directions are horizontal, the normal
of their plane is the world's up as the camera sees it: its tilt and roll.

Used by the add-on's **Focal Length from Lines** (Camera panel), which writes
the result into the clip's camera as a known focal length.
"""

from dataclasses import dataclass, field

import numpy as np

__all__ = ["LinesFocal", "focal_from_lines", "up_tilt_roll", "MIN_LINE_PX", "MISFIT_PX", "POOR_REL_STD"]

MIN_LINE_PX = 10.0      # a marked line shorter than this has no direction to speak of
POOR_REL_STD = 0.05     # above this relative uncertainty the result is a warning, not a measurement
MISFIT_PX = 3.0         # a line this far from where the others of its direction meet is named...
MISFIT_SIGMAS = 4.0     # ... when that is this many of its standard deviations


@dataclass
class LinesFocal:
    """Outcome of :func:`focal_from_lines`.

    Attributes
    ----------
    focal_px : float or None
        None when the lines do not give one (``status`` "failed").
    rel_std : float
        Relative standard deviation of ``focal_px`` for ``sigma_px`` of
        endpoint error (``inf`` when failed).
    vanishing_points : ndarray (2, 3)
        Homogeneous vanishing points of the two directions (pixels, last
        coordinate 1 for a finite point, 0 at infinity), unit norm.
    status : str
        ``"ok"``, ``"poor"`` (``rel_std`` above :data:`POOR_REL_STD`) or ``"failed"``.
    message : str
        What was found, or what to change in the lines.
    line_residuals_px : list of two lists of float
        Each line's far endpoint's distance (px) from the line through its near
        endpoint and its direction's vanishing point: how well the lines meet.
    up_camera : ndarray (3,) or None
        The unit normal of the plane of the two directions in camera axes
        (OpenCV: x right, y down, z forward), signed to point up the image: the
        world's up direction when both directions are horizontal (floor edges,
        horizontal wall edges).  None when failed.
    up_std_deg : float
        Its uncertainty (degrees, one standard deviation) for ``sigma_px``.
    misfits : list of (int, int or None, float)
        ``(direction, line, px)`` (0-based): in a direction of four or more
        lines, the one without which the others meet best, when its far endpoint
        lies off the line from its start to where they meet by more than
        :data:`MISFIT_SIGMAS` standard deviations (for ``sigma_px``) and
        :data:`MISFIT_PX`: a line along another direction, or a misplaced end;
        ``line`` None for three lines that do not meet at one point (which one is
        wrong cannot be told).  They make the status ``"poor"``.
    """

    focal_px: object
    rel_std: float
    vanishing_points: np.ndarray
    status: str
    message: str
    line_residuals_px: list = field(default_factory=list)
    up_camera: object = None
    up_std_deg: float = float("inf")
    misfits: list = field(default_factory=list)


def _check_lines(lines, name):
    a = np.asarray(lines, float)
    if a.ndim != 3 or a.shape[1:] != (2, 2):
        raise ValueError(f"{name}: expected lines as an array of shape (n, 2, 2) "
                         f"(n lines, two endpoints, u and v in pixels), got shape {a.shape}")
    if len(a) < 2:
        raise ValueError(f"{name}: a direction needs at least 2 lines to meet, got {len(a)}; "
                         "mark another line of the same direction")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name}: endpoints must be finite numbers")
    lengths = np.linalg.norm(a[:, 1] - a[:, 0], axis=-1)
    short = np.flatnonzero(lengths < MIN_LINE_PX)
    if len(short):
        raise ValueError(f"{name}: line {int(short[0]) + 1} is {lengths[short[0]]:.1f} px long; "
                         f"make each line at least {MIN_LINE_PX:g} px, as long as the edge it follows")
    return a


def _vanishing_point(lines, scale):
    """Homogeneous meeting point (3,) of lines (n, 2, 2) given in coordinates divided by ``scale``."""
    p = np.concatenate([lines[:, 0] / scale, np.ones((len(lines), 1))], axis=1)
    q = np.concatenate([lines[:, 1] / scale, np.ones((len(lines), 1))], axis=1)
    ell = np.cross(p, q)
    ell = ell / np.linalg.norm(ell[:, :2], axis=1, keepdims=True)
    _, _, vt = np.linalg.svd(ell)
    v = vt[-1]
    return v / np.linalg.norm(v)


def _focal(lines_1, lines_2, principal, scale):
    """``(num, den, v1, v2)``: ``f^2 = num / den * scale^2`` (pixels squared; ``den`` 0 for a
    vanishing point at infinity), ``v`` homogeneous in centred, scaled coordinates."""
    c = np.asarray(principal, float)
    v1 = _vanishing_point(lines_1 - c, scale)
    v2 = _vanishing_point(lines_2 - c, scale)
    # f^2 / scale^2 = -(x1 x2 + y1 y2) / (w1 w2), written without dividing by w
    num = -(v1[0] * v2[0] + v1[1] * v2[1])
    den = v1[2] * v2[2]
    return num, den, v1, v2


def focal_from_lines(lines_1, lines_2, principal_px, sigma_px=1.0, line_names=None):
    """Focal length (pixels) from lines along two perpendicular directions of the scene.

    Parameters
    ----------
    lines_1, lines_2 : array_like, shape (n, 2, 2)
        Lines of each direction (e.g. the floor's lengthwise and crosswise
        edges), ``n >= 2``, each as two endpoints ``(u, v)`` in image pixels
        (origin top left, as the capture's points).  Lens distortion must be
        removed already.
    principal_px : array_like, shape (2,)
        Principal point (pixels).
    sigma_px : float
        Endpoint error (pixels) the uncertainty is given for.
    line_names : (list of str, list of str), optional
        What the messages call each line (e.g. the add-on's ``A1``, ``B2``);
        default "line k of direction d".

    Returns
    -------
    LinesFocal
        ``status`` "failed" (``focal_px`` None) when a direction's lines are
        parallel in the image, or the two directions' vanishing points lie
        on the same side of the principal point (then they are not
        perpendicular in the scene); the message says which.

    Raises
    ------
    ValueError
        Malformed input: shapes, fewer than two lines a direction, a line
        shorter than :data:`MIN_LINE_PX`, a non-positive ``sigma_px``.
    """
    a = _check_lines(lines_1, "lines_1")
    b = _check_lines(lines_2, "lines_2")
    if line_names is not None and [len(x) for x in line_names] != [len(a), len(b)]:
        raise ValueError(f"line_names: expected {len(a)} and {len(b)} names, got "
                         f"{[len(x) for x in line_names]}")
    c = np.asarray(principal_px, float)
    if c.shape != (2,) or not np.all(np.isfinite(c)):
        raise ValueError(f"principal_px: expected two finite pixel coordinates, got {principal_px!r}")
    if not (np.isfinite(sigma_px) and sigma_px > 0):
        raise ValueError(f"sigma_px: expected a positive endpoint error in pixels, got {sigma_px!r}")
    scale = float(max(np.abs(np.concatenate([a, b]).reshape(-1, 2) - c).max(), 1.0))
    _, _, v1, v2 = _focal(a, b, c, scale)
    vps = np.stack([_homogeneous_px(v1, c, scale), _homogeneous_px(v2, c, scale)])
    residuals = [_residuals(a, vps[0]), _residuals(b, vps[1])]
    for i, (v, lines) in enumerate(((v1, a), (v2, b)), start=1):
        # a vanishing point beyond 1000 image sizes: the lines are parallel in
        # the image, their direction parallel to the image plane
        if abs(v[2]) < 1e-3 * np.linalg.norm(v[:2]):
            return LinesFocal(None, np.inf, vps, "failed",
                              f"the lines of direction {i} are parallel in the image: that direction "
                              "runs across the view and gives no focal length; mark edges that "
                              "recede from the camera (converge in the image)", residuals)
    estimate = _estimate(a, b, c, scale)
    if estimate is None:
        return LinesFocal(None, np.inf, vps, "failed",
                          "the two directions' vanishing points lie on the same side of the image "
                          "centre, so they are not perpendicular in the scene: mark two directions "
                          "at right angles (e.g. a floor's lengthwise and crosswise edges)", residuals)
    f, up = estimate
    rel, up_std = _uncertainty(a, b, c, scale, f, up, sigma_px)
    misfits = [(d, i, px) for d, lines in enumerate((a, b)) for i, px in _misfits(lines, c, scale, sigma_px)]
    status = "ok" if rel <= POOR_REL_STD and not misfits else "poor"
    n1, n2 = len(a), len(b)
    message = (f"focal length {f:.0f} px from {n1} + {n2} lines, about ±{100 * rel:.1f} % "
               f"for {sigma_px:g} px of error in the endpoints")
    if rel > POOR_REL_STD:
        message += ("; poorly determined: mark longer lines, more of them, or edges that converge "
                    "more steeply")
    def name(d, i):
        if line_names is not None:
            return line_names[d][i]
        return f"line {i + 1} of direction {d + 1}"

    for d, i, px in misfits:
        if i is None:
            both = ", ".join(name(d, k) for k in range(len((a, b)[d])))
            message += (f"; {both} do not meet at one point ({px:.1f} px off): one runs along another "
                        "direction or is misplaced; a fourth line of that direction would tell which")
        else:
            message += (f"; {name(d, i)} is {px:.1f} px off where the others of its direction meet: "
                        "check that it runs along that direction")
    return LinesFocal(f, rel, vps, status, message, residuals, up, up_std, misfits)


def _loo_miss(lines, i, c, scale):
    """Distance (px) of line ``i``'s far end from the line through its start and the others'
    vanishing point."""
    others = np.delete(lines, i, axis=0)
    vp = _homogeneous_px(_vanishing_point(others - c, scale), c, scale)
    return _residuals(lines[i:i + 1], vp)[0]


def _misfits(lines, c, scale, sigma):
    """``[(line or None, px)]``: with four or more lines, the one whose removal leaves the
    others meeting best, when it misses their vanishing point by more than MISFIT_SIGMAS
    standard deviations and MISFIT_PX; with three, which one cannot be told (any two
    meet), so None for the one missing most.

    A miss's standard deviation is that of endpoint noise ``sigma`` carried through the
    others' vanishing point (central differences): a far vanishing point of short lines
    moves a lot.
    """
    n = len(lines)
    if n < 3:
        return []
    if n >= 4:
        def spread(i):
            others = np.delete(lines, i, axis=0)
            vp = _homogeneous_px(_vanishing_point(others - c, scale), c, scale)
            return float(np.sqrt(np.mean(np.square(_residuals(others, vp)))))
        suspects = [int(np.argmin([spread(i) for i in range(n)]))]
    else:
        suspects = range(n)
    best = None
    for i in suspects:
        miss = _loo_miss(lines, i, c, scale)
        D = _derivatives(lambda m: _loo_miss(m, i, c, scale), lines, 1e-3 * sigma)
        z = miss / max(sigma * np.sqrt(np.sum(D ** 2)), 1e-9)
        if best is None or z > best[0]:
            best = (z, i, miss)
    z, i, miss = best
    if z <= MISFIT_SIGMAS or miss <= MISFIT_PX:
        return []
    return [(i if n >= 4 else None, float(miss))]


def _homogeneous_px(v, c, scale):
    """A vanishing point in scaled, centred coordinates -> pixels, unit-norm homogeneous."""
    out = np.array([v[0] * scale + c[0] * v[2], v[1] * scale + c[1] * v[2], v[2]])
    return out / np.linalg.norm(out)


def _residuals(lines, vp):
    """Distance (px) of each line's far endpoint from the line through its near endpoint and ``vp``."""
    out = []
    for p, q in lines:
        if abs(vp[2]) < 1e-12:
            d = vp[:2]
        else:
            d = vp[:2] / vp[2] - p
        n = np.linalg.norm(d)
        if n < 1e-12:
            out.append(0.0)
            continue
        d = d / n
        e = q - p
        out.append(float(abs(e[0] * d[1] - e[1] * d[0])))
    return out


def _up(v1, v2, f_scaled):
    """Unit normal of the two directions' plane (camera axes), pointing up the image (-y)."""
    d1 = np.array([v1[0], v1[1], v1[2] * f_scaled])
    d2 = np.array([v2[0], v2[1], v2[2] * f_scaled])
    n = np.cross(d1, d2)
    n = n / np.linalg.norm(n)
    return -n if n[1] > 0 else n


def _estimate(a, b, c, scale):
    """``(f, up)`` of lines ``a``, ``b``; None where the vanishing points do not give one."""
    num, den, v1, v2 = _focal(a, b, c, scale)
    f2 = num / den * scale ** 2
    if not f2 > 0:
        return None
    f = float(np.sqrt(f2))
    return f, _up(v1, v2, f / scale)


def _derivatives(fun, x, h):
    """Central differences (x.size, ...) of ``fun`` in every coordinate of ``x``; None
    where ``fun`` returns None."""
    out = []
    for idx in np.ndindex(x.shape):
        xp, xm = x.copy(), x.copy()
        xp[idx] += h
        xm[idx] -= h
        fp, fm = fun(xp), fun(xm)
        if fp is None or fm is None:
            return None
        out.append((np.asarray(fp, float) - np.asarray(fm, float)) / (2 * h))
    return np.array(out)


def _uncertainty(a, b, c, scale, f, up, sigma):
    """Relative std of f and std (degrees) of the up direction when every endpoint
    coordinate has error ``sigma``."""
    n = len(a)

    def estimate(x):
        e = _estimate(x[:n], x[n:], c, scale)
        return None if e is None else np.r_[e[0], e[1]]

    D = _derivatives(estimate, np.concatenate([a, b]), 1e-3 * sigma)
    if D is None:
        return float("inf"), float("inf")
    du = D[:, 1:] - np.outer(D[:, 1:] @ up, up)      # the part that turns the direction
    return (float(sigma * np.sqrt(np.sum(D[:, 0] ** 2)) / f),
            float(np.degrees(sigma * np.sqrt(np.sum(du ** 2)))))


def up_tilt_roll(up_camera):
    """Tilt and roll (rad) of the static camera model (:mod:`.camera`) whose world up,
    seen in camera axes, is ``up_camera``: ``static_rotation(tilt, roll) @ [0, 0, 1]``.

    Raises ValueError unless ``up_camera`` is a finite 3-vector of non-zero length.
    """
    u = np.asarray(up_camera, float)
    n = np.linalg.norm(u) if u.shape == (3,) else 0.0
    if not (np.all(np.isfinite(u)) and n > 1e-9):
        raise ValueError(f"up_camera: expected a non-zero 3-vector, got {up_camera!r}")
    u = u / n
    # R e_z = Rz(roll) Rx(tilt) (0, -1, 0) = (sin r cos t, -cos r cos t, -sin t)
    tilt = float(np.arcsin(np.clip(-u[2], -1.0, 1.0)))
    roll = float(np.arctan2(u[0], -u[1]))
    return tilt, roll
