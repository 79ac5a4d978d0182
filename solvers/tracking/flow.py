"""Starting guess for a segment from pyramidal Lucas-Kanade flow.

Linear interpolation of the keyframes (the paper's start) is a fine start for a
slow limb, but a foot in a jump leaves the straight line by several times its
own width, out of reach of the histogram objective's basin.  Frame-to-frame
motion is small even then, so each point is followed through the segment by
OpenCV's pyramidal Lucas-Kanade flow from both keyframes.  Flow drifts; the
drift of each pass is removed by spreading its miss at the far keyframe
linearly over the segment, and the two passes are blended, each trusted most
near its own keyframe.  A point the flow loses in either direction falls back
to linear interpolation.  The histogram objective then refines the guess.
"""

import cv2
import numpy as np

__all__ = ["flow_guess"]

_LK = dict(winSize=(21, 21), maxLevel=3,
           criteria=(cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 20, 0.03))


# flow is only needed near the points: a crop this far around them keeps
# every pyramid level's window inside (the pyramid build dominates the cost)
_MARGIN = 64


def crop_frames(gray, X, margin=_MARGIN):
    """Copies of the frames around the points' bounding box, and the box origin (x, y).

    Parameters
    ----------
    gray : sequence of ndarray (H, W) uint8
    X : ndarray (..., 2)
        Points (px) the crop must contain, with ``margin`` to spare.
    """
    H, W = gray[0].shape
    pts = np.asarray(X, float).reshape(-1, 2)
    pts = pts[np.isfinite(pts).all(axis=1)]
    x0 = int(np.clip(np.floor(pts[:, 0].min()) - margin, 0, W - 1))
    x1 = int(np.clip(np.ceil(pts[:, 0].max()) + margin, x0 + 1, W))
    y0 = int(np.clip(np.floor(pts[:, 1].min()) - margin, 0, H - 1))
    y1 = int(np.clip(np.ceil(pts[:, 1].max()) + margin, y0 + 1, H))
    return [np.ascontiguousarray(g[y0:y1, x0:x1]) for g in gray], np.array([x0, y0], float)


def displacement(g0, g1, X, max_error=1.0):
    """Flow of points ``X (P, 2)`` from image ``g0`` to ``g1``; NaN where unreliable.

    A measurement is kept when both directions succeed and the backward flow
    returns within ``max_error`` px of the start.
    """
    p0 = (np.asarray(X, float) - 0.5).astype(np.float32).reshape(-1, 1, 2)
    p1, st1, _ = cv2.calcOpticalFlowPyrLK(g0, g1, p0, None, **_LK)
    back, st2, _ = cv2.calcOpticalFlowPyrLK(g1, g0, p1, None, **_LK)
    fb = np.linalg.norm((back - p0).reshape(-1, 2), axis=1)
    ok = (st1.reshape(-1) == 1) & (st2.reshape(-1) == 1) & (fb < max_error)
    d = (p1 - p0).reshape(-1, 2).astype(float)
    d[~ok] = np.nan
    return d


def _follow(gray, start, order):
    """Follow points frame to frame; returns ``(T+1, P, 2)`` and ``ok (T+1, P)``."""
    T1 = len(gray)
    P = len(start)
    out = np.full((T1, P, 2), np.nan)
    ok = np.zeros((T1, P), bool)
    cur = start.astype(np.float32).reshape(-1, 1, 2) - 0.5   # OpenCV: pixel centres at integers
    alive = np.ones(P, bool)
    out[order[0]] = start
    ok[order[0]] = True
    for prev, nxt in zip(order[:-1], order[1:]):
        new, status, _ = cv2.calcOpticalFlowPyrLK(gray[prev], gray[nxt], cur, None, **_LK)
        alive &= status.reshape(-1) == 1
        cur = np.where(alive[:, None, None], new, cur)
        out[nxt] = cur.reshape(-1, 2) + 0.5
        ok[nxt] = alive
    return out, ok


def flow_guess(gray, uv0, uv1):
    """Blend of forward and backward flow tracks, pinned to both keyframes.

    Parameters
    ----------
    gray : sequence of ndarray (H, W) uint8
        The segment's frames in gray levels, both keyframes included.
    uv0, uv1 : ndarray (P, 2)
        The points at the first and last keyframe (px, image convention).

    Returns
    -------
    guess : ndarray (T+1, P, 2)
        Guessed positions; rows 0 and T are the keyframes.
    fwd, bwd : ndarray (T+1, P, 2)
        The drift-corrected forward and backward tracks (linear interpolation
        for a point the flow lost).
    """
    T = len(gray) - 1
    uv0 = np.asarray(uv0, float)
    uv1 = np.asarray(uv1, float)
    w = np.linspace(0.0, 1.0, T + 1)[:, None, None]
    linear = (1 - w) * uv0 + w * uv1
    crop, origin = crop_frames(gray, np.concatenate([linear.reshape(-1, 2),
                                                np.full((1, 2), 0.0) + uv0.min(0) - _MARGIN,
                                                np.full((1, 2), 0.0) + uv0.max(0) + _MARGIN]))
    fwd, okf = _follow(crop, uv0 - origin, list(range(T + 1)))
    bwd, okb = _follow(crop, uv1 - origin, list(range(T, -1, -1)))
    fwd += origin
    bwd += origin
    good = okf.all(axis=0) & okb.all(axis=0)
    fwd = fwd + w * (uv1 - np.where(good[:, None], fwd[-1], uv1))
    bwd = bwd + (1 - w) * (uv0 - np.where(good[:, None], bwd[0], uv0))
    blend = (1 - w) * fwd + w * bwd
    guess = np.where(good[None, :, None], blend, linear)
    fwd = np.where(good[None, :, None], fwd, linear)
    bwd = np.where(good[None, :, None], bwd, linear)
    guess[0] = uv0
    guess[-1] = uv1
    return guess, fwd, bwd


def local_motion(gray, X):
    """Lucas-Kanade displacement of every point from each frame to the next.

    Parameters
    ----------
    gray : sequence of ndarray (H, W) uint8
        The segment's frames (T+1).
    X : ndarray (T+1, P, 2)
        Where to measure: the current estimate of the points (px).

    Returns
    -------
    motion : ndarray (T, P, 2)
        Displacement from frame ``t`` to ``t + 1`` (px).
    error : ndarray (T, P)
        Forward-backward error of the measurement (px; infinite where the
        flow failed): a small value means the patch was followed both ways.
    """
    T = len(gray) - 1
    P = X.shape[1]
    motion = np.zeros((T, P, 2))
    error = np.full((T, P), np.inf)
    for t in range(T):
        # a crop per pair of frames: a body crossing the image needs only its
        # own surroundings at each step (the pyramids' cost grows with area)
        crop, origin = crop_frames(gray[t:t + 2], X[t:t + 2])
        p0 = (X[t] - 0.5 - origin).astype(np.float32).reshape(-1, 1, 2)
        p1, st1, _ = cv2.calcOpticalFlowPyrLK(crop[0], crop[1], p0, None, **_LK)
        back, st2, _ = cv2.calcOpticalFlowPyrLK(crop[1], crop[0], p1, None, **_LK)
        ok = (st1.reshape(-1) == 1) & (st2.reshape(-1) == 1)
        motion[t] = (p1 - p0).reshape(-1, 2)
        fb = np.linalg.norm((back - p0).reshape(-1, 2), axis=1)
        error[t] = np.where(ok, fb, np.inf)
    return motion, error
