"""The ``track`` stage: 2D tracking of the track points between keyframes.

``track_capture(capture, log) -> Capture`` (the calling convention of
:mod:`solvers.stages`): for every actor with ``track_points``, every segment
between consecutive keyframes is tracked (:func:`.segment.track_segment`),
each point gets a confidence (:func:`.occlusion.point_confidence`), and the
points not judged lost become ``"track"`` observations whose ``weight`` is
that confidence.  The user's own observations (``"key"``, ``"drag"``) are
handed back unchanged; a ``"drag"`` at an in-between frame is a constraint the
track passes through exactly (and no ``"track"`` observation is written
there).

Re-solving after a correction: ``segments="stale"`` re-tracks only the
segments that hold a ``"drag"`` newer than their tracking (a drag at a frame
that still has a ``"track"`` observation of the same point) or that were never
tracked; a list of frame numbers re-tracks the segments containing them.
Every other segment keeps its ``"track"`` observations.

Frames are read with OpenCV from ``video.path`` one segment at a time, so a
long clip never sits in memory.
"""

import dataclasses
import time

import cv2
import numpy as np

from .. import names
from ..errors import SolveError
from ..formats import DocumentError, Observations, validate_video
from ..formats.video import video_rotation
from .features import quantize
from .model import build_model
from .occlusion import ConfidenceOptions, point_confidence
from .segment import TrackOptions, one_thread, track_segment
from .video import read_frames

__all__ = ["track_capture", "check_capture", "stale_segments", "segments_to_track"]


def check_capture(capture):
    """Raise :class:`DocumentError` for a capture the tracker cannot use.

    Every track point must be annotated (``"key"`` or ``"drag"``) at every
    keyframe, and consecutive keyframes must be at least two frames apart (a
    segment needs a frame between its keyframes).  Actors without track
    points are not checked.
    """
    for i, actor in enumerate(capture.actors):
        if not actor.track_points:
            continue
        path = f"actors[{i}]"
        for p in actor.track_points:
            if p not in names.POINT_INDEX:
                raise DocumentError(f"{path}.track_points", f"{p!r} is not a skeleton point")
        ks = list(actor.keyframes)
        for a, b in zip(ks[:-1], ks[1:]):
            if b - a < 2:
                raise DocumentError(f"{path}.keyframes",
                                    f"keyframes {a} and {b} are {b - a} frame apart; the tracker needs "
                                    "at least one frame between keyframes: remove one of them")
        for k in ks:
            uv = actor.keyframe_uv(k)
            for p in actor.track_points:
                if not np.isfinite(uv[names.POINT_INDEX[p]]).all():
                    raise DocumentError(f"{path}.track_points",
                                        f"{p!r} is not annotated at keyframe {k}: every track point "
                                        "needs a position at every keyframe; annotate it there or "
                                        "remove it from track_points")


def stale_segments(actor):
    """Segments ``(k0, k1)`` of an actor that need tracking again.

    A segment is stale when none of its in-between frames has a ``"track"``
    observation (never tracked), or when a ``"drag"`` of a track point at an
    in-between frame coexists with a ``"track"`` observation of the same
    point there (the correction came after the tracking: a fresh track never
    writes one where a drag is).
    """
    obs = actor.observations
    tracked = set(names.POINT_INDEX[p] for p in actor.track_points)
    track = obs.source == "track"
    drag = obs.source == "drag"
    track_at = set(zip(obs.frame[track].tolist(), obs.point[track].tolist()))
    out = []
    ks = list(actor.keyframes)
    for a, b in zip(ks[:-1], ks[1:]):
        inside = (obs.frame > a) & (obs.frame < b)
        if not (inside & track).any():
            out.append((a, b))
            continue
        for f, p in zip(obs.frame[inside & drag].tolist(), obs.point[inside & drag].tolist()):
            if p in tracked and (f, p) in track_at:
                out.append((a, b))
                break
    return out


def segments_to_track(actor, segments=None):
    """The segments ``(k0, k1)`` of an actor to (re-)track.

    Parameters
    ----------
    actor : Actor
    segments : None, "stale", range or iterable of int
        None: all; ``"stale"``: :func:`stale_segments`; frame numbers: the
        segments containing them (a keyframe selects both its segments); a
        ``range(lo, hi + 1)``: the segments overlapping frames ``lo..hi``.
    """
    ks = list(actor.keyframes)
    pairs = list(zip(ks[:-1], ks[1:]))
    if segments is None:
        return pairs
    if isinstance(segments, str):
        if segments != "stale":
            raise ValueError(f"segments: expected None, 'stale' or frame numbers, got {segments!r}")
        return stale_segments(actor)
    if isinstance(segments, range) and segments.step == 1:
        # a span of frames (the command line's --segments LO..HI): overlap
        if not len(segments):
            return []
        lo, hi = segments[0], segments[-1]
        return [(a, b) for a, b in pairs if a <= hi and lo <= b]
    frames = [int(f) for f in segments]
    return [(a, b) for a, b in pairs if any(a <= f <= b for f in frames)]


def _runs(pairs):
    """Group consecutive segments into frame ranges read in one pass."""
    runs = []
    for a, b in pairs:
        if runs and runs[-1][-1][1] == a:
            runs[-1].append((a, b))
        else:
            runs.append([(a, b)])
    return runs


def _track_actor(capture, actor, pairs, log, options, confidence, done, total):
    """New observations of one actor: its user rows, kept tracks and new tracks."""
    model = build_model(actor.track_points, options.joint_discs)
    idx = np.array([names.POINT_INDEX[p] for p in model.points])
    obs = actor.observations
    drags = obs.select(obs.source == "drag")
    keep = np.ones(len(obs), bool)
    for a, b in pairs:
        keep &= ~((obs.source == "track") & (obs.frame > a) & (obs.frame < b))
    rows = [obs.select(keep)]
    video = capture.video
    path = capture.video_file()
    rotation = video_rotation(capture)
    n_lost = n_points = 0
    for run in _runs(pairs):
        first, last = run[0][0], run[-1][1]
        bins, gray = {}, {}
        seg = 0
        a, b = run[seg]
        for f, img in read_frames(path, first, last, video.width, video.height, rotation):
            bins[f] = quantize([img], options.bins)[0]
            gray[f] = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
            while seg < len(run) and f == run[seg][1]:
                a, b = run[seg]
                log.check_cancelled()
                log.progress(done / total, f"tracking {actor.name}: frames {a}-{b}")
                new, lost, n = _track_pair(actor, model, idx, drags, a, b, bins, gray,
                                           options, confidence, log)
                rows.append(new)
                n_lost += lost
                n_points += n
                for g in [g for g in bins if g < b]:
                    del bins[g], gray[g]
                seg += 1
                done += 1
    if n_points:
        log.info(f"{actor.name}: {n_points - n_lost} of {n_points} tracked positions reported, "
                 f"{n_lost} judged lost (left unobserved)")
    return Observations.concat(*rows), done


def _track_pair(actor, model, idx, drags, a, b, bins, gray, options, confidence, log):
    """Track one segment; return its ``"track"`` observations, lost count, point count."""
    frames = list(range(a, b + 1))
    Q = np.stack([bins[f] for f in frames])
    G = [gray[f] for f in frames]
    uv0 = actor.keyframe_uv(a)[idx]
    uv1 = actor.keyframe_uv(b)[idx]
    local = {int(p): j for j, p in enumerate(idx)}
    constraints = {}
    inside = (drags.frame > a) & (drags.frame < b)
    for f, p, uv in zip(drags.frame[inside], drags.point[inside], drags.uv[inside]):
        if int(p) in local:
            constraints[(int(f) - a, local[int(p)])] = tuple(float(x) for x in uv)
    res = track_segment(Q, model, uv0, uv1, constraints, options, gray=G)
    conf, lost = point_confidence(model, res, confidence)
    fr, pt, uv, w = [], [], [], []
    for t in range(1, len(frames) - 1):
        for j in range(model.n_points):
            if lost[t, j] or (t, j) in constraints or not np.isfinite(res.uv[t, j]).all():
                continue
            fr.append(frames[t])
            pt.append(idx[j])
            uv.append(res.uv[t, j])
            w.append(round(float(max(conf[t, j], 0.05)), 3))
    n = (len(frames) - 2) * model.n_points - len(constraints)
    n_lost = int(lost[1:-1].sum())
    if n and n_lost > 0.5 * n:
        log.warning(f"{actor.name}: frames {a}-{b}: {n_lost} of {n} positions judged lost; "
                    "add a keyframe in between or drag the lost points")
    if res.status == 0:
        log.info(f"{actor.name}: frames {a}-{b}: the solver stopped at its evaluation budget")
    new = Observations(np.array(fr, np.int64), np.array(pt, np.int64), np.array(uv).reshape(-1, 2),
                       np.array(["track"] * len(fr)), np.array(w))
    return new, n_lost, n


def track_capture(capture, log, segments=None, options=TrackOptions(),
                  confidence=ConfidenceOptions()):
    """Track every actor's ``track_points`` between its keyframes.

    Parameters
    ----------
    capture : Capture
    log : solvers.log.Log
    segments : None, "stale" or iterable of int
        Which segments to (re-)track; see :func:`segments_to_track`.
    options : TrackOptions
    confidence : ConfidenceOptions

    Returns
    -------
    Capture
        A new capture: the input's annotations unchanged, ``"track"``
        observations of the re-tracked segments replaced by new ones.

    Raises
    ------
    DocumentError
        The video does not open or disagrees with the capture, a track point
        is not annotated at a keyframe, or keyframes are less than two frames
        apart.
    SolveError
        A segment could not be tracked.
    Cancelled
        ``log`` says the user stopped the run.
    """
    check_capture(capture)
    work = [(i, a, segments_to_track(a, segments)) for i, a in enumerate(capture.actors)
            if a.track_points]
    if not work:
        log.warning("no actor has track_points: nothing to track")
        return dataclasses.replace(capture, actors=list(capture.actors))
    validate_video(capture, log)
    total = max(1, sum(len(p) for _, _, p in work))
    done = 0
    actors = list(capture.actors)
    t0 = time.perf_counter()
    for i, actor, pairs in work:
        if not pairs:
            continue
        try:
            with one_thread():
                new_obs, done = _track_actor(capture, actor, pairs, log, options, confidence,
                                             done, total)
        except (ValueError, np.linalg.LinAlgError) as e:
            if isinstance(e, DocumentError):
                raise
            raise SolveError(f"tracking actor {actor.name!r} failed: {e}") from e
        actors[i] = dataclasses.replace(actor, observations=new_obs)
    log.progress(1.0, "tracking done")
    log.info(f"tracked {done} segment(s) in {time.perf_counter() - t0:.1f} s")
    return dataclasses.replace(capture, actors=actors)
