"""Prepare a solver job from the scene, and apply what it produced.

:func:`prepare` exports the clip's capture (``capture_io``) into a fresh
folder and returns a :class:`~.jobs.SolverJob` with a :class:`Plan`; nothing in
the scene changes.  Once the job has succeeded, :func:`apply` brings its
output in, all or nothing:

* ``track``: the tracker's ``"track"`` observations become non-keyed markers
  of the chosen points (keyed markers, the user's annotation, are never
  touched);
* ``reconstruct``: the result replaces the actors' previous result objects
  (``result_import.import_motions``, which keeps the old result when building
  fails), and each new armature gets its review data (below);
* a segment re-solve: the segment is merged into the previous result
  (``refine.merge_segment``) and the merged result is imported the same way.

Review data on each result armature (saved with the file, replaced with it):

* ``_videomocap_result`` (hidden): the actor's result document (JSON), the
  source of the review overlay and of segment re-solves;
* ``reprojection_px``: per-frame reprojection error (px) keyed in the
  armature's action (graph editor), at the frames with observations;
* ``_videomocap_review_frames`` / ``_videomocap_review_errors`` /
  ``_videomocap_review_worst_points``: per frame, as arrays (NaN: nothing
  observed) and the farthest point; ``videomocap_reprojection_mean_px``,
  ``..._max_px``, ``videomocap_worst_frame``.

Context contract: :func:`prepare` and :func:`apply` need ``context.scene``
and ``context.view_layer``; :func:`apply` leaves Object Mode.
"""

import json
import os
import shutil
import uuid
from dataclasses import dataclass, field

import bpy
import numpy as np

from ..solvers import formats, names
from . import annotation, capture_io, jobs, keyframes, marker_weights, refine, result_import, result_pose
from . import conversions as conv
from .armature_io import actor_of

__all__ = ["ApplyError", "Plan", "prepare", "apply", "review", "attach_review", "merge_tracked",
           "points_of_limbs", "result_armature", "RESULT_PROP", "ERROR_PROP"]

RESULT_PROP = "_videomocap_result"
REVISION_PROP = "_videomocap_result_rev"
FRAMES_PROP = "_videomocap_review_frames"
ERRORS_PROP = "_videomocap_review_errors"
WORST_POINTS_PROP = "_videomocap_review_worst_points"
ERROR_PROP = "reprojection_px"
MEAN_PROP = "videomocap_reprojection_mean_px"
MAX_PROP = "videomocap_reprojection_max_px"
WORST_FRAME_PROP = "videomocap_worst_frame"

KINDS = ("KEYFRAMES", "TRACK", "INTERPOLATE", "ALL", "SEGMENT")
TITLES = {"KEYFRAMES": "Key Poses", "TRACK": "Track Joints", "INTERPOLATE": "Interpolate",
          "ALL": "Solve All", "SEGMENT": "Re-solve Segment"}


class ApplyError(RuntimeError):
    """A job's output could not be brought into the scene; nothing was changed."""


@dataclass
class Plan:
    """What a job runs, and what :func:`apply` does with its files.

    Attributes
    ----------
    kind : str
        One of :data:`KINDS`.
    clip_name : str
    actors : list of str
        The actors the job solves (their previous results are replaced).
    capture : dict
        The capture document the job started from (its observations score the result).
    track_points : dict
        ``{actor: [points]}`` the tracker follows (``TRACK`` and ``ALL``).
    tracked_path, result_path : str
        Files the steps write.
    segment : refine.Segment or None
    previous : dict
        ``{actor: result document}`` a segment is merged into.
    """

    kind: str
    clip_name: str
    actors: list
    capture: dict
    track_points: dict = field(default_factory=dict)
    tracked_path: str = ""
    result_path: str = ""
    segment: object = None
    previous: dict = field(default_factory=dict)


def points_of_limbs(limbs):
    """Points of the bones of ``limbs`` (names of ``names.LIMBS``), in ``names.POINTS`` order."""
    wanted = set()
    for limb in limbs:
        if limb not in names.LIMBS:
            raise ValueError(f"unknown limb '{limb}': use one of {', '.join(names.LIMBS)}")
        for bone in names.LIMBS[limb]:
            wanted.update(names.BONE_ENDS[bone])
    return [p for p in names.POINTS if p in wanted]


def result_armature(actor_name):
    """The result armature of ``actor_name`` or None."""
    return result_import.actor_armatures().get(actor_name)


# ---------------------------------------------------------------- prepare

def _export(context, clip, actors, track_points=None):
    try:
        doc, log = capture_io.export_capture(context.scene, clip)
    except capture_io.CaptureError as err:
        raise ApplyError(str(err)) from err
    missing = [a for a in actors if a not in {x["name"] for x in doc["actors"]}]
    if missing:
        raise ApplyError(f"clip '{clip.name}' has no actor '{missing[0]}'")
    doc["actors"] = [a for a in doc["actors"] if a["name"] in actors]
    for a in doc["actors"]:
        if track_points is not None:
            a["track_points"] = list(track_points.get(a["name"], []))
    try:
        return capture_io.validate(doc), log
    except capture_io.CaptureError as err:
        raise ApplyError(str(err)) from err


def _write(doc, folder, name):
    path = os.path.join(folder, name)
    formats.write_json_atomic(path, doc)
    return path


def prepare(context, kind, clip, actors, track_points=None, frame=None, stage=None, track_frame=None):
    """Export the capture and build the job of ``kind``; the scene is not changed.

    Parameters
    ----------
    context : bpy.types.Context
    kind : str
        ``KEYFRAMES`` (key poses), ``TRACK``, ``INTERPOLATE`` (reconstruct
        everything), ``ALL`` (track, then reconstruct) or ``SEGMENT`` (re-solve
        the segment(s) around ``frame`` of the one actor).
    clip : bpy.types.MovieClip
    actors : list of str
    track_points : dict, optional
        ``{actor: [points]}`` for ``TRACK`` and ``ALL`` (default: each actor's
        Track Points).
    frame : int, optional
        Clip frame of a ``SEGMENT`` re-solve.
    stage : str, optional
        ``"keyframes"`` or ``"all"`` for the reconstruction (``ALL`` and
        ``SEGMENT`` choose by themselves when None).
    track_frame : int, optional
        ``TRACK``: track again only the segment(s) around this clip frame
        (``python -m solvers track --segments``); the others keep their tracks.

    Returns
    -------
    job : jobs.SolverJob
        Not started.
    plan : Plan
    log : list of (str, str)
        Export messages to show.

    Raises
    ------
    ApplyError
        Nothing to solve, or the capture cannot be exported.
    """
    if kind not in KINDS:
        raise ValueError(f"unknown job kind {kind!r}")
    if not actors:
        raise ApplyError(f"clip '{clip.name}' has no actor: add one in VideoMocap > Actors")
    if kind in ("TRACK", "ALL") and track_points is None:
        track_points = {a.name: [p for p in names.POINTS if p in a.track_points]
                        for a in clip.videomocap.actors if a.name in actors}
    capture, log = _export(context, clip, actors, track_points if kind in ("TRACK", "ALL") else None)
    if kind in ("TRACK", "ALL"):
        empty = [a for a in actors if not track_points.get(a)]
        if len(empty) == len(actors):
            raise ApplyError("no point to track: choose points or limbs in Track Joints "
                             "(or the actor's Track Points)")
    plan = Plan(kind, clip.name, list(actors), capture, dict(track_points or {}))
    folder = jobs.new_workdir()
    try:
        settings = context.scene.videomocap
        steps = _steps(plan, folder, frame, stage, settings.use_physics, track_frame,
                       physics_args=_physics_args(settings))
    except BaseException:
        shutil.rmtree(folder, ignore_errors=True)
        raise
    return jobs.SolverJob(steps, folder, title=TITLES[kind]), plan, log


# the force-rate weight of Key Poses > Refitted, Smooth Forces (docs/design/interpolation.md)
SMOOTH_FORCE_RATE = 15.0


def force_rate(settings):
    """The force-rate weight the scene's Solver settings ask for, or None (the default, off)."""
    return SMOOTH_FORCE_RATE if settings.physics_mode == 'REFINED' else None


def _physics_args(settings):
    """Command-line options of the physics stage from the scene's Solver settings."""
    args = ["--mu", f"{float(settings.friction_mu):g}"] if settings.friction_mu > 0 else []
    if settings.physics_mode == 'HELD':
        args += ["--key-poses", "hard"]
    elif settings.physics_mode == 'REFINED':
        args += ["--key-poses", "refit"]
    if force_rate(settings) is not None:
        args += ["--force-rate", f"{force_rate(settings):g}"]
    if not settings.soft_contact_ends:
        args += ["--soft-ends", "0"]
    if not settings.adaptive_smoothing:
        args += ["--loosen", "0"]
    return args


def soft_ends(settings):
    """The soft-contact-ends length the Solver settings ask for (s), or None (the default)."""
    return None if settings.soft_contact_ends else 0.0


def _steps(plan, folder, frame, stage, use_physics, track_frame=None, physics_args=()):
    capture_path = _write(plan.capture, folder, "capture.json")
    plan.result_path = os.path.join(folder, "result.json")
    plan.tracked_path = os.path.join(folder, "tracked.json")
    if stage is not None:
        use_physics = stage == "all"
    if plan.kind == "TRACK":
        extra = [] if track_frame is None else ["--segments", str(int(track_frame))]
        return [jobs.Step("Track joints", ["track", capture_path, "-o", plan.tracked_path, *extra],
                          plan.tracked_path)]
    if plan.kind == "KEYFRAMES":
        return [jobs.Step("Key poses", ["reconstruct", capture_path, "-o", plan.result_path,
                                        "--stage", "keyframes"], plan.result_path)]
    if plan.kind == "INTERPOLATE":
        physics = list(physics_args) if (stage or "all") == "all" else []
        return [jobs.Step("Interpolate", ["reconstruct", capture_path, "-o", plan.result_path,
                                          "--stage", stage or "all", *physics], plan.result_path)]
    if plan.kind == "ALL":
        return [jobs.Step("Track joints", ["track", capture_path, "-o", plan.tracked_path],
                          plan.tracked_path, weight=0.3),
                jobs.Step("Reconstruct", ["reconstruct", plan.tracked_path, "-o", plan.result_path,
                                          "--stage", "all" if use_physics else "keyframes",
                                          *(physics_args if use_physics else ())],
                          plan.result_path, weight=0.7)]
    return _segment_steps(plan, folder, frame, stage, physics_args)


def _segment_steps(plan, folder, frame, stage, physics_args=()):
    if len(plan.actors) != 1:
        raise ApplyError("a segment is re-solved for one actor at a time")
    name = plan.actors[0]
    arm = result_armature(name)
    previous = _stored_result(arm)
    if previous is None:
        raise ApplyError(f"actor '{name}' has no result to refine: solve it first "
                         "(Key Poses or Interpolate)")
    actor = plan.capture["actors"][0]
    try:
        segment = refine.segment_for_frame(actor["keyframes"], frame)
    except refine.RefineError as err:
        raise ApplyError(str(err)) from err
    if stage is None:
        stage = "all" if refine.covers_every_frame(previous.actor(name).frames, segment.lo,
                                                   segment.hi) else "keyframes"
    if stage == "keyframes" and not any(segment.replaces([k])[0] for k in actor["keyframes"]):
        raise ApplyError(f"actor '{name}' has key poses only and frame {segment.frame} is no "
                         f"keyframe: a correction there is used by Interpolate (or make the "
                         "frame a secondary keyframe)")
    try:
        # Key poses are solved together (one skeleton for all keyframes, about a second):
        # re-solve them all with the previous camera and merge the segment's; the physics
        # runs on the segment's frames only.
        part = refine.slice_capture(plan.capture, name, segment, previous.camera,
                                    limit_frames=stage != "keyframes")
        part = capture_io.validate(part)
    except (refine.RefineError, capture_io.CaptureError) as err:
        raise ApplyError(str(err)) from err
    plan.segment = segment
    plan.previous = {name: json.loads(arm[RESULT_PROP])}
    path = _write(part, folder, "segment.json")
    physics = list(physics_args) if stage == "all" else []       # the solve it corrects had them
    return [jobs.Step(f"Re-solve {segment.label}",
                      ["reconstruct", path, "-o", plan.result_path, "--stage", stage, *physics],
                      plan.result_path)]


# ---------------------------------------------------------------- apply

def apply(context, job, plan):
    """Bring a succeeded job's output into the scene; return messages ``(level, text)``.

    Raises
    ------
    ApplyError
        The output cannot be read or built; the scene is as before.
    """
    if job.state != jobs.SUCCEEDED:
        raise ApplyError(f"{job.title} did not succeed: {job.error or job.state}")
    clip = bpy.data.movieclips.get(plan.clip_name)
    if clip is None:
        raise ApplyError(f"the clip '{plan.clip_name}' was removed while solving; nothing imported")
    log = []
    tracked = None
    if plan.kind in ("TRACK", "ALL"):
        tracked = _read_capture(plan.tracked_path)
        _check_tracked(tracked, plan)
    result_doc = None
    if plan.kind != "TRACK":
        result_doc = _read_result(plan.result_path)
        if plan.kind == "SEGMENT":
            result_doc, notes = _merge(plan, result_doc)
            log += notes
    # Everything is read and checked: from here on the scene changes.
    if tracked is not None:
        counts = merge_tracked(clip, tracked, plan.track_points)
        log.append(("INFO", "Tracked markers: " + ", ".join(
            f"{actor} {n}" for actor, n in counts.items())))
    if result_doc is not None:
        capture = tracked if tracked is not None else plan.capture
        log += import_result_doc(context, clip, result_doc, capture)
    return log


def _read_capture(path):
    try:
        return capture_io.read_capture(path)
    except capture_io.CaptureError as err:
        raise ApplyError(f"the tracker's output is unreadable: {err}") from err


def _check_tracked(tracked, plan):
    got = {a["name"]: a for a in tracked["actors"]}
    for name in plan.actors:
        if name not in got:
            raise ApplyError(f"the tracker's output lacks actor '{name}'")


def _read_result(path):
    try:
        doc = formats.read_json(path)
        formats.parse_result(doc)
    except OSError as err:
        raise ApplyError(f"cannot read the result {path}: {err.strerror or err}") from err
    except formats.DocumentError as err:
        raise ApplyError(f"the solver wrote an invalid result: {err}") from err
    return doc


def _merge(plan, segment_doc):
    name = plan.actors[0]
    try:
        previous = formats.parse_result(plan.previous[name])
        merged, notes = refine.merge_segment(previous, formats.parse_result(segment_doc), name,
                                             plan.segment)
        doc = formats.result_to_dict(merged)
        formats.parse_result(doc)
    except (refine.RefineError, formats.DocumentError) as err:
        raise ApplyError(f"cannot merge the re-solved {plan.segment.label}: {err}") from err
    return doc, notes + [("INFO", f"{name}: {plan.segment.label} re-solved and merged")]


def import_result_doc(context, clip, doc, capture=None):
    """Import a result document for its actors and attach their review data.

    Parameters
    ----------
    context : bpy.types.Context
    clip : bpy.types.MovieClip
        The clip the result's frames belong to (for the frame offset).
    doc : dict
        A valid result document.
    capture : dict, optional
        The capture it was solved from (scores the result); None: no errors.

    Returns
    -------
    list of (str, str)

    Raises
    ------
    ApplyError
        The document cannot be shown or the build failed; the previous result is kept.
    """
    try:
        result, motions = result_pose.read_result(doc)
    except formats.DocumentError as err:
        raise ApplyError(f"the result cannot be imported: {err}") from err
    if context.mode != 'OBJECT' and bpy.ops.object.mode_set.poll():
        bpy.ops.object.mode_set(mode='OBJECT')
    offset = conv.clip_to_scene_frame(clip, 1) - 1
    try:
        armatures = result_import.import_motions(context, motions, offset)
    except Exception as err:  # the import removed what it built: the previous result stays
        raise ApplyError(f"import failed, the previous result is kept: {err}") from err
    log = []
    observations = {a["name"]: a.get("observations") or [] for a in (capture or {}).get("actors", [])}
    for motion, actor in zip(motions, result.actors):
        log += [("WARNING", w) for w in motion.warnings]
        one = {k: v for k, v in doc.items() if k != "actors"}
        one["actors"] = [a for a in doc["actors"] if a["name"] == actor.name]
        errors = attach_review(armatures[actor.name], one, observations.get(actor.name),
                               offset)
        text = f"{actor.name}: {len(actor.frames)} frames {int(actor.frames[0])}..{int(actor.frames[-1])}"
        if errors is not None and errors.observed.any():
            text += (f", reprojection {errors.mean:.2f} px mean, worst {errors.max:.2f} px "
                     f"at frame {errors.worst_frame}")
        log.append(("INFO", text))
    return log


# ---------------------------------------------------------------- review data

def _fcurves_and_groups(obj):
    ad = obj.animation_data
    action = ad.action if ad is not None else None
    if action is None:
        return None, None
    if not keyframes.LAYERED_ACTIONS:
        return action.fcurves, action.groups
    from bpy_extras import anim_utils
    bag = anim_utils.action_get_channelbag_for_slot(action, ad.action_slot)
    return (None, None) if bag is None else (bag.fcurves, bag.groups)


def attach_review(arm, doc, observations=None, frame_offset=0):
    """Store a one-actor result document and its reprojection errors on ``arm``.

    Parameters
    ----------
    arm : bpy.types.Object
        The actor's result armature.
    doc : dict
        Result document with that one actor.
    observations : list of dict, optional
        The capture's observations of the actor; None: errors unknown.
    frame_offset : int
        Scene frame minus clip frame (keys of the ``reprojection_px`` curve).

    Returns
    -------
    refine.ReprojectionErrors or None
    """
    result = formats.parse_result(doc)
    actor = result.actors[0]
    arm[RESULT_PROP] = json.dumps(doc, separators=(",", ":"))
    arm[REVISION_PROP] = uuid.uuid4().hex
    frames = np.asarray(actor.frames, dtype=int)
    arm[FRAMES_PROP] = frames.tolist()
    if observations is None:
        for key in (ERRORS_PROP, WORST_POINTS_PROP, MEAN_PROP, MAX_PROP, WORST_FRAME_PROP):
            if key in arm:
                del arm[key]
        return None
    errors = refine.reprojection_errors(actor, result.camera, observations)
    arm[ERRORS_PROP] = errors.per_frame.tolist()
    arm[WORST_POINTS_PROP] = "\n".join(errors.worst_point)
    observed = errors.observed
    if observed.any():
        arm[MEAN_PROP] = errors.mean
        arm[MAX_PROP] = errors.max
        arm[WORST_FRAME_PROP] = errors.worst_frame
        arm[ERROR_PROP] = errors.mean
        arm.id_properties_ui(ERROR_PROP).update(
            description="Mean distance between the reprojected joints and the 2D observations "
                        "at this frame (pixels)", min=0.0, soft_max=50.0, precision=2)
        fcurves, groups = _fcurves_and_groups(arm)
        if fcurves is not None:
            keyframes.write_channels(fcurves, groups, frames[observed] + frame_offset,
                                     [keyframes.Channel(f'["{ERROR_PROP}"]', 0,
                                                        errors.per_frame[observed],
                                                        "Review", "LINEAR")])
    return errors


@dataclass
class Review:
    """What the overlay and the panels show of one actor's result."""

    actor: str
    result: object          # solvers.formats.Result, one actor
    frames: np.ndarray      # clip frames of the result
    errors: object = None   # np.ndarray per frame (NaN: unobserved), or None
    worst_points: list = None

    @property
    def motion(self):
        """The result's one actor (solvers.formats.ActorResult)."""
        return self.result.actors[0]

    def index(self, frame):
        """Index of clip ``frame`` in the result, or None."""
        i = int(np.searchsorted(self.frames, frame))
        return i if i < len(self.frames) and self.frames[i] == frame else None

    def summary(self):
        """ReprojectionErrors of the stored values, or None."""
        if self.errors is None:
            return None
        return refine.ReprojectionErrors(self.frames, self.errors, self.worst_points or
                                         [""] * len(self.frames), np.full(len(self.frames), np.nan))


_cache = {}


def _stored_result(arm):
    r = review(arm)
    return None if r is None else r.result


def review(arm):
    """The :class:`Review` stored on a result armature (cached), or None."""
    if arm is None or RESULT_PROP not in arm:
        return None
    key = (arm.name_full, arm.get(REVISION_PROP, ""))
    hit = _cache.get(arm.as_pointer())
    if hit is not None and hit[0] == key:
        return hit[1]
    try:
        result = formats.parse_result(json.loads(arm[RESULT_PROP]))
    except (ValueError, formats.DocumentError):
        return None
    errors = np.array(arm[ERRORS_PROP], dtype=float) if ERRORS_PROP in arm else None
    worst = str(arm.get(WORST_POINTS_PROP, "")).split("\n") if WORST_POINTS_PROP in arm else None
    frames = np.asarray(result.actors[0].frames, dtype=int)
    if errors is not None and errors.shape != frames.shape:
        errors = None
    value = Review(actor_of(arm) or result.actors[0].name, result, frames, errors, worst)
    if len(_cache) > 32:
        _cache.clear()
    _cache[arm.as_pointer()] = (key, value)
    return value


def reprojected_markers(clip, rev, frame):
    """The result's joints at clip ``frame`` as marker coordinates of ``clip``.

    Returns
    -------
    co : ndarray, shape (18, 2)
        Normalised marker coordinates (bottom-left origin, on the distorted
        footage, as the clip's markers); NaN for a point behind the camera.
    or None when the result has no pose at that frame.
    """
    i = rev.index(frame)
    if i is None:
        return None
    seen = refine.project_frame(rev.result.camera, frame, rev.motion.joints_world[i])
    if seen is None:
        return None
    uv, depth = seen
    width, height = clip.size
    if width <= 0 or height <= 0:
        return None
    lens = conv.lens_from_tracking_camera(clip.tracking.camera, width, height)
    co = np.full((len(names.POINTS), 2), np.nan)
    ok = (depth > 0) & np.all(np.isfinite(uv), axis=1)
    if ok.any():
        co[ok] = conv.capture_uv_to_markers(uv[ok], width, height, lens)
    return co


# ---------------------------------------------------------------- tracked markers

def merge_tracked(clip, tracked, track_points):
    """Write the tracker's observations of the chosen points as non-keyed markers.

    For each actor and each of its chosen points, within the capture's frames:
    non-keyed markers (an earlier tracking) are replaced by the new ones;
    keyed markers (the user's placed or occluded points) stay as they are.

    Returns
    -------
    dict
        ``{actor: number of markers written}``.
    """
    width, height = clip.size
    lens = conv.lens_from_tracking_camera(clip.tracking.camera, width, height)
    video = tracked["video"]
    first, last = int(video["frame_start"]), int(video["frame_end"])
    counts = {}
    for actor in tracked["actors"]:
        points = set(track_points.get(actor["name"], []))
        obj = capture_io.tracking_object(clip, actor["name"])
        if obj is None or not points:
            continue
        rows = [o for o in actor.get("observations") or []
                if o.get("source") == "track" and o["point"] in points]
        co = conv.capture_uv_to_markers([o["uv"] for o in rows], width, height, lens) \
            if rows else np.zeros((0, 2))
        by_point, weights = {}, {}
        for o, c in zip(rows, co):
            by_point.setdefault(o["point"], {})[int(o["frame"])] = c
            weights.setdefault(o["point"], {})[int(o["frame"])] = float(o.get("weight", 1.0))
        # the tracker's confidence of each written marker (Interpolate reads it back)
        marker_weights.replace_weights(clip, actor["name"],
                                       {p: weights.get(p, {}) for p in points},
                                       frames=range(first, last + 1))
        n = 0
        for point in names.POINTS:
            if point not in points:
                continue
            new = by_point.get(point, {})
            track = obj.tracks.get(point)
            if track is None:
                if not new:
                    continue
                track = obj.tracks.new(name=point, frame=min(new))
                track.markers[0].is_keyed = False
            stale = [m.frame for m in track.markers
                     if not m.is_keyed and first <= m.frame <= last and m.frame not in new]
            for frame in stale:
                track.markers.delete_frame(frame)
            ox, oy = track.offset
            for frame, (x, y) in sorted(new.items()):
                old = track.markers.find_frame(frame, exact=True)
                if old is not None and old.is_keyed:
                    continue
                m = track.markers.insert_frame(frame, co=(float(x) - ox, float(y) - oy))
                m.mute = False
                m.is_keyed = False
                n += 1
        counts[actor["name"]] = n
    return counts


# ---------------------------------------------------------------- secondary keyframes

def prefill_keyframe(clip, actor, frame, mode="AUTO"):
    """Keyed markers at a new keyframe, from the tracks or the reprojected result.

    Points that already have a keyed marker (placed or occluded) at ``frame``
    are left alone.  ``mode``: ``AUTO`` (a tracked marker there, else the
    reprojected result), ``TRACKS``, ``RESULT`` or ``NONE``.

    Returns
    -------
    dict
        ``{"tracks": n, "result": n}``, how many points each source filled.
    """
    obj = capture_io.tracking_object(clip, actor.name)
    counts = {"tracks": 0, "result": 0}
    if obj is None or mode == "NONE":
        return counts
    co = None
    if mode in ("AUTO", "RESULT"):
        rev = review(result_armature(actor.name))
        co = reprojected_markers(clip, rev, frame) if rev is not None else None
    for j, point in enumerate(names.POINTS):
        m = annotation.marker_at(obj, point, frame)
        if m is not None and m.is_keyed:
            continue
        if m is not None and not m.mute and mode in ("AUTO", "TRACKS"):
            m.is_keyed = True
            counts["tracks"] += 1
            continue
        if co is not None and np.all(np.isfinite(co[j])) and np.all((co[j] >= 0) & (co[j] <= 1)):
            # place_point takes the displayed position (marker co + track offset), as co is
            annotation.place_point(clip, obj, point, frame, (float(co[j][0]), float(co[j][1])))
            counts["result"] += 1
    return counts
