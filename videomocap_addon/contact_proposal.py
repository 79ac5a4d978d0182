"""Propose ground contacts from the annotated keyframes, for the user to accept.

A foot point (``names.FOOT_CONTACT_POINTS``) is proposed on the ground from
keyframe ``a`` to keyframe ``b`` when, at every consecutive pair of keyframes
in between, it is *low* at both and *still* between them:

* from the image (static camera): low = its sole (the point moved down by
  the sole's share of the body) is near the lowest the same foot point is
  seen at that place of the floor, and not far above the other foot; still =
  it moved less than ``still_tol`` body heights in the image, and so did its
  tracked markers between the two keyframes when there are some. A moving
  camera moves the image of a planted foot, so the image test is refused
  there;
* from 3D key poses (the keyframe solver's result, Z up, ground ``z = 0``):
  low = the sole under the point within ``height_tol`` m of the ground;
  still = it moved less than ``still_tol`` m.

Both are conservative: a contact starts and ends at keyframes, the user
stretches it to the frames where the foot really lands and lifts. Only numpy.
"""

import numpy as np

from ..solvers import names
from ..solvers.skeleton import default_sole_heights

FOOT = names.FOOT_CONTACT_POINTS
_P = names.POINT_INDEX
MIN_POINTS = 5  # fewer annotated points: no body height to judge by


def _sole_share(point, height_m=1.75):
    """Height of the sole below ``point`` as a share of the body height."""
    soles = default_sole_heights(height_m)
    return soles["ankle" if point.startswith("ankle") else "toe"] / height_m


def _runs(frames, pair_ok):
    """Maximal runs of consecutive keyframes joined by ``pair_ok[i]`` (between
    keyframe i and i+1) -> ``[(start frame, end frame), ...]``."""
    out, start = [], None
    for i, ok in enumerate(pair_ok):
        if ok and start is None:
            start = i
        if not ok and start is not None:
            out.append((int(frames[start]), int(frames[i])))
            start = None
    if start is not None:
        out.append((int(frames[start]), int(frames[len(pair_ok)])))
    return out


_ARMS = {"shoulder.L", "elbow.L", "wrist.L", "shoulder.R", "elbow.R", "wrist.R"}
_BODY = [_P[p] for p in names.POINTS if p not in _ARMS]


def propose_from_image(frames, uv, observed, between=None, low_tol=0.06, still_tol=0.05):
    """Ground contacts from 2D keyframe annotation (static camera).

    The body height in the image at a keyframe is the vertical extent of its
    annotated points without the arms (raised arms do not make a body
    taller). A foot sole is low when it is within ``low_tol`` body heights of
    the lowest this point's sole is seen near the same image column at any
    keyframe (its footprint, seen from a static camera: a foot in the air
    above its take-off or landing spot is not low), and within ``2 low_tol``
    of the lowest sole at that keyframe (the other foot may stand nearer the
    camera, so lower in the image).

    Parameters
    ----------
    frames : array of int, shape (K,)
        Keyframes, increasing.
    uv : ndarray, shape (K, 18, 2)
        Annotated points (capture pixels, ``v`` down); anything where not observed.
    observed : ndarray of bool, shape (K, 18)
    between : dict or None
        ``{point: (frames (M,), uv (M, 2))}``: observations at other frames
        (the 2D tracker's). When a foot point has some between two keyframes,
        every one of them must also stay within ``still_tol`` of its keyframe
        positions: a foot that left the ground and came back is not still.
    low_tol, still_tol : float
        Tolerances in body heights.

    Returns
    -------
    list of (point, start, end)
    """
    between = between or {}
    frames = np.asarray(frames, int)
    uv = np.asarray(uv, float)
    observed = np.asarray(observed, bool)
    K = len(frames)
    if K < 2:
        return []
    scale = np.full(K, np.nan)
    for k in range(K):
        body = [i for i in _BODY if observed[k, i]]
        if observed[k].sum() >= MIN_POINTS and len(body) >= 2:
            v = uv[k, body, 1]
            scale[k] = v.max() - v.min()
    foot = [_P[p] for p in FOOT]
    sole_v = np.full((K, len(FOOT)), np.nan)
    for k in range(K):
        if scale[k] > 0:
            for j, p in enumerate(FOOT):
                if observed[k, _P[p]]:
                    sole_v[k, j] = uv[k, _P[p], 1] + _sole_share(p) * scale[k]
    known = ~np.isnan(sole_v)
    u = uv[:, foot, 0]
    low = np.zeros((K, len(FOOT)), bool)
    for k in range(K):
        if not known[k].any():
            continue
        lowest_here = np.nanmax(sole_v[k])
        for j in range(len(FOOT)):
            if not known[k, j]:
                continue
            # the same point's lowest sole near this image column: its own
            # footprint (other feet stand at other depths, so elsewhere in v)
            near = known[:, j] & (np.abs(u[:, j] - u[k, j]) < 0.1 * scale[k])
            own_floor = sole_v[near, j].max()
            low[k, j] = (sole_v[k, j] >= own_floor - low_tol * scale[k]
                         and sole_v[k, j] >= lowest_here - 2 * low_tol * scale[k])
    out = []
    for j, p in enumerate(FOOT):
        f_mid, uv_mid = between.get(p, (np.zeros(0, int), np.zeros((0, 2))))
        f_mid, uv_mid = np.asarray(f_mid, int), np.asarray(uv_mid, float).reshape(-1, 2)
        ok = []
        for k in range(K - 1):
            s = np.nanmean(scale[k:k + 2])
            a, b = uv[k, _P[p]], uv[k + 1, _P[p]]
            still = s > 0 and np.linalg.norm(b - a) < still_tol * s
            inside = (f_mid > frames[k]) & (f_mid < frames[k + 1])
            if still and inside.any():
                still = np.linalg.norm(uv_mid[inside] - 0.5 * (a + b), axis=1).max() \
                    < still_tol * s
            ok.append(bool(low[k, j] and low[k + 1, j] and still))
        out += [(p, a, b) for a, b in _runs(frames, ok)]
    return _sorted(out)


def propose_from_world(frames, points, height_m=None, height_tol=0.04, still_tol=0.04, soles=None):
    """Ground contacts from 3D key poses (world, Z up, ground ``z = 0``).

    Parameters
    ----------
    frames : array of int, shape (K,)
    points : ndarray, shape (K, 18, 3)
        Point positions (m); NaN where unknown.
    height_m : float or None
        The actor's height (scales the default sole heights); None: 1.75 m.
    height_tol, still_tol : float
        Metres.
    soles : dict or None
        ``{"ankle": m, "toe": m}``, the actor's heel and ball heights where known
        (footwear included: a platform sole stands the feet higher than the
        tolerance); a key absent: the default at ``height_m``.

    Returns
    -------
    list of (point, start, end)
    """
    frames = np.asarray(frames, int)
    X = np.asarray(points, float)
    soles = {**default_sole_heights(height_m or 1.75), **(soles or {})}
    out = []
    for p in FOOT:
        sole = soles["ankle" if p.startswith("ankle") else "toe"]
        z = X[:, _P[p], 2] - sole
        low = np.abs(z) < height_tol
        ok = [bool(low[k] and low[k + 1]
                   and np.linalg.norm(X[k + 1, _P[p]] - X[k, _P[p]]) < still_tol)
              for k in range(len(frames) - 1)]
        out += [(p, a, b) for a, b in _runs(frames, ok)]
    return _sorted(out)


def _sorted(contacts):
    return sorted(contacts, key=lambda c: (c[1], FOOT.index(c[0])))


def overlaps(contact, existing):
    """Whether ``(point, start, end)`` overlaps a ground contact in
    ``existing`` (``[(point, start, end), ...]``) of the same point."""
    p, a, b = contact
    return any(q == p and not (b < s or e < a) for q, s, e in existing)
