"""Confidence of every tracked point, and which ones are lost.

A point is judged **lost** at a frame, and left unobserved, when

- its own region (the disc around it; for a point without one, all its bones)
  was taken as hidden by the occlusion pass (:func:`.segment.point_hidden`):
  the position there is only a bridge across the gap; or
- its confidence falls below ``min_confidence``.

The confidence multiplies independent checks:

``appearance``  how much worse the point's disc matches its template than it
                does typically over the segment:
                ``exp(-(max(0, d - d_typical) / appearance_scale)^2)``;
``motion``      whether the local image patch at the tracked position moves
                the way the track does, from the previous frame and to the
                next: ``1 / (1 + (e / motion_scale)^2)`` with ``e`` the smaller
                of the two forward-backward flow errors plus the gap between
                the flow and the track's own step;
``agreement``   the distance from the solution to the nearer sequential
                pass (scale ``agreement_scale`` px, fourth power);
``consistency`` the distance between the forward and backward sequential
                passes, in disc radii (a global check: where the passes from
                the two keyframes part ways, one of them lost the point, and
                a solution that follows either can be wrong while every
                local check passes);
``speed``       the point's mean speed between the keyframes, in disc radii
                per frame (a point that crosses most of its disc every frame
                outruns the tracker: motion blur, large steps), over at least
                ``speed_min_frames`` frames (closer keyframes keep it);
``neighbour``   a constant factor where one of the point's bones is hidden
                (an occluder next to the point may have dragged it).

The first two are 1 for a point tracked on a clean, textured limb; the
appearance drops when something covers or changes the point's surroundings,
the motion check when the tracked position slides over the image instead of
moving with it.  The last three were added against the wrong-but-confident
positions of the benchmark (``docs/design/tracking.md``, *Occlusion and
confidence*).
"""

from dataclasses import dataclass

import numpy as np

from .segment import point_hidden

__all__ = ["ConfidenceOptions", "point_confidence"]


@dataclass(frozen=True)
class ConfidenceOptions:
    """Thresholds of the lost-point test.

    Attributes
    ----------
    appearance_scale : float
        Excess Bhattacharyya distance over the segment's typical one at which
        the appearance factor falls to 1/e.
    motion_scale : float
        Flow disagreement (px) at which the motion factor halves.
    agreement_scale : float
        Distance (px) between the solution and the nearer sequential pass at
        which the agreement factor halves.
    disagreement_scale : float
        Distance between the two sequential passes, in disc radii, at which
        the consistency factor halves (0: off).
    speed_scale : float
        A point's mean speed between the keyframes, in disc radii per frame,
        at which the speed factor halves (0: off).
    speed_min_frames : float
        The speed is the point's travel between the keyframes over the
        segment's frames, but over at least this many: a segment shorter than
        that is checked on its travel.  A tracker that follows a fast point
        over few frames from each keyframe stays on it, so closer keyframes
        keep fast limbs (0: the speed per frame at any length, as before
        session 30).  Measured (``benchmarks/tracking.py --no-csrt --every N``;
        ``docs/design/tracking.md``, "Session 30"): keyframes every 6 frames,
        positions withheld 28.0 -> 20.3 % clean, 38.2 -> 32.3 % occluded, no
        more over 15 px; the DeepMimic run's 76 -> 55 %; the default 0.5 s
        spacing (11-15 frames) unchanged.
    neighbour_hidden : float
        Factor on the confidence of a point at a frame where one of its
        bones is hidden (1: off).
    min_confidence : float
        Points below this are reported lost.
    """

    appearance_scale: float = 0.12
    motion_scale: float = 3.0
    agreement_scale: float = 6.0
    disagreement_scale: float = 1.75
    speed_scale: float = 0.7
    speed_min_frames: float = 11.0
    neighbour_hidden: float = 0.6
    min_confidence: float = 0.4


def point_confidence(model, result, options=ConfidenceOptions()):
    """Confidence ``(T+1, P)`` in [0, 1] and the lost mask of a tracked segment.

    Parameters
    ----------
    model : TrackModel
    result : SegmentResult
    options : ConfidenceOptions

    Returns
    -------
    confidence : ndarray (T+1, P)
        1 at the keyframes.
    lost : ndarray (T+1, P) bool
        Never at the keyframes.
    """
    T1, P = result.uv.shape[:2]
    G = len(model.bones)
    conf = np.ones((T1, P))
    has_disc = np.zeros(P, bool)
    has_disc[model.discs] = True
    d = np.zeros((T1, P))
    d[:, model.discs] = result.distance[:, G:]
    for p in np.flatnonzero(~has_disc):
        bones = np.flatnonzero((model.bone_ends == p).any(axis=1))
        d[:, p] = result.distance[:, bones].min(axis=1)
    inner = d[1:-1]
    typical = np.percentile(inner, 25, axis=0, keepdims=True)
    appearance = np.exp(-(np.maximum(inner - typical, 0.0) / options.appearance_scale) ** 2)
    conf[1:-1] = appearance
    if result.flow is not None:
        step = np.diff(result.uv, axis=0)                         # (T, P, 2)
        e = result.flow_error + np.linalg.norm(step - result.flow, axis=2)
        e_in = e[:-1]     # previous frame -> this one
        e_out = e[1:]     # this one -> next frame
        e_best = np.minimum(e_in, e_out)
        conf[1:-1] *= 1.0 / (1.0 + (e_best / options.motion_scale) ** 2)
    radius = result.point_radius
    if radius is None:
        radius = np.full((T1, P), np.inf)     # no scale known: the scaled checks are off
    if result.passes is not None:
        fwd, bwd = result.passes
        g = np.minimum(np.linalg.norm(result.uv[1:-1] - fwd, axis=2),
                       np.linalg.norm(result.uv[1:-1] - bwd, axis=2))
        conf[1:-1] *= 1.0 / (1.0 + (g / options.agreement_scale) ** 4)
        if options.disagreement_scale > 0:
            # passes from the two keyframes that part ways: at least one lost
            # the point, and a solution that follows either may be wrong
            # while it looks right (smooth, matching, moving with the image)
            fb = np.linalg.norm(fwd - bwd, axis=2)
            conf[1:-1] *= 1.0 / (1.0 + (fb / (options.disagreement_scale * radius[1:-1])) ** 8)
    if options.speed_scale > 0 and T1 > 2:
        # a point that crosses most of its own disc every frame outruns the
        # kernel tracker (motion blur, large steps): add keyframes there
        # over a few frames from each keyframe the passes stay on a fast point: a short
        # segment is judged on its travel (speed_min_frames), which closer keyframes cut
        frames = max(T1 - 1, options.speed_min_frames)
        speed = np.linalg.norm(result.uv[-1] - result.uv[0], axis=1) / frames
        scale = options.speed_scale * radius.mean(axis=0)
        conf[1:-1] *= 1.0 / (1.0 + (speed / scale) ** 8)[None]
    if options.neighbour_hidden != 1.0 and G:
        # a bone of the point is hidden: the occluder covers part of the
        # point's surroundings, and its own disc may be dragged by it
        near = np.zeros((T1, P), bool)
        for g, (a, b) in enumerate(model.bone_ends):
            near[:, a] |= result.hidden[:, g]
            near[:, b] |= result.hidden[:, g]
        conf = np.where(near, options.neighbour_hidden * conf, conf)
    lost = point_hidden(model, result.hidden) | (conf < options.min_confidence)
    lost[0] = lost[-1] = False
    conf[0] = conf[-1] = 1.0
    return conf, lost
