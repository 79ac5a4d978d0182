"""Which way the body turns between keyframes: the root's yaw branch of every key pose.

A key pose gives the root's yaw up to a full turn, and the motion between two keyframes
is interpolated in yaw: from 176 degrees to 9 it turns back 167 degrees, to 369 forward
193.  The keyframe stage hands each key pose's yaw on the nearest branch, which is the
truth only while the body turns less than half a turn between keyframes.  DeepMimic's
cartwheel (``benchmarks/interpolation.py --motions cartwheel --hand-contacts
--contact-tol 0.03 --estimated-keys``) turns 88 / 191 / 80 degrees between its four
keyframes: on the nearest branch the middle segment unwinds the wrong way round, up to
43 cm from the recording.  Where a turn is near half a turn either way
(``AMBIGUOUS_TURN_RAD``), the frames between tell: the motion propagated from the key
poses through the tracked frames (``init.propagated_motion``) reprojects far worse on
the wrong branch, its forward and backward passes meeting a turn apart.  A full turn of
the root's yaw is the same pose, so the contact places and every other segment stay as
they were.
"""

from dataclasses import replace

import numpy as np

from ..skeleton import DOF_INDEX, forward_kinematics
from .init import propagated_motion

__all__ = ["choose_turns", "AMBIGUOUS_TURN_RAD"]

YAW = DOF_INDEX["root.yaw"]
# a turn between consecutive keyframes this near half a turn may be the other way round
AMBIGUOUS_TURN_RAD = np.radians(120.0)
TWO_PI = 2.0 * np.pi


def _with_turns(prob, turns):
    """``prob.key_q`` with the yaw of key 0 kept and every next one ``turns`` on."""
    key_q = prob.key_q.copy()
    key_q[1:, YAW] = key_q[0, YAW] + np.cumsum(turns)
    return key_q


def choose_turns(prob):
    """Each key pose's root yaw on the branch the frames between imply.

    Parameters
    ----------
    prob : ActorProblem
        Its key poses as the keyframe stage gave them.

    Returns
    -------
    key_q : ndarray (K, 37)
        The key poses, root yaw unwrapped: consecutive keyframes turn by the nearest
        branch, or by the other way round where that turn passes
        ``AMBIGUOUS_TURN_RAD`` and the propagated motion reprojects better on it.
    flipped : list of (int, int, float, float)
        The segments turned the other way round: first and last keyframe, and the
        propagated motion's mean reprojection (px) on the nearest branch and on the
        one kept.
    """
    d = np.diff(prob.key_q[:, YAW])
    near = d - TWO_PI * np.round(d / TWO_PI)
    ambiguous = np.flatnonzero(np.abs(near) > AMBIGUOUS_TURN_RAD)
    if not len(ambiguous):
        return _with_turns(prob, near), []
    other = near.copy()
    other[ambiguous] -= np.sign(near[ambiguous]) * TWO_PI
    # each segment's passes start from its own two key poses, so one propagated motion
    # per branch set answers every ambiguous segment at once
    from .pipeline import _reprojection     # the result's own per-frame figure (pipeline imports us)
    errs = []
    for turns in (near, other):
        q = propagated_motion(replace(prob, key_q=_with_turns(prob, turns)))
        errs.append(_reprojection(prob, forward_kinematics(q, prob.lengths))[1])
    turns, flipped = near.copy(), []
    for s in ambiguous:
        a, b = prob.index(prob.key_frames[s]) + 1, prob.index(prob.key_frames[s + 1])
        if b <= a:
            continue
        e_near, e_other = (float(np.nanmean(e[a:b])) if np.isfinite(e[a:b]).any() else np.inf for e in errs)
        if e_other < e_near:
            turns[s] = other[s]
            flipped.append((int(prob.key_frames[s]), int(prob.key_frames[s + 1]), e_near, e_other))
    return _with_turns(prob, turns), flipped
