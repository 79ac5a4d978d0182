"""Export a movie clip's annotation as a capture document and import one back.

Each actor (``clip.videomocap.actors``) is the clip's tracking object of the
same name; its tracks named by skeleton points (``solvers/names.py``) are its
2D observations. Per marker: muted (disabled) = unobserved; ``is_keyed`` =
set by the user: ``"key"`` on a keyframe, ``"drag"`` elsewhere; not keyed =
``"track"`` (follows from the tracker). Lens distortion is removed on export
and re-applied on import (:mod:`.conversions`). Documents are plain dicts,
validated by ``solvers.formats`` (the contract's reader and writer).

Import checks the whole document before changing anything, so bad input
leaves the clip untouched.
"""

import os

import numpy as np

from ..solvers import formats, names
from . import camera_io, marker_weights
from . import conversions as conv

CAPTURE_FORMAT = formats.CAPTURE_FORMAT


class CaptureError(ValueError):
    """The clip cannot be exported, or a document cannot be imported.

    ``str()`` is one line naming the field or setting and how to fix it.
    """


def active_clip(context):
    """The clip being edited (Clip Editor) or else the scene's active clip."""
    return getattr(context, "edit_movieclip", None) or context.scene.active_clip


def validate(doc):
    """Check a capture dict against the contract (``solvers.formats``);
    return it normalised. Raises CaptureError naming the field."""
    try:
        return formats.capture_to_dict(formats.parse_capture(doc))
    except ValueError as err:
        raise CaptureError(str(err)) from err


# ---------------------------------------------------------------- export

def export_capture(scene, clip, capture_path=None):
    """Build the capture dict of ``clip``'s actors. Returns ``(doc, log)``.

    ``capture_path``: where the document will be written; ``video.path`` is
    made relative to its folder. Reads the scene at other frames for a moving
    camera and restores the current frame. Raises CaptureError.
    """
    settings = scene.videomocap
    actors = list(clip.videomocap.actors)
    if not actors:
        raise CaptureError(f"clip '{clip.name}' has no actors: add one in VideoMocap > Actors")
    width, height = camera_io.clip_size(clip)
    try:
        lens = conv.lens_from_tracking_camera(clip.tracking.camera, width, height)
        camera, frames, log = camera_io.read_camera(scene, clip, settings, 1,
                                                    int(clip.frame_duration))
    except ValueError as err:
        raise CaptureError(str(err)) from err
    frame_start, frame_end = frames[0], frames[-1]
    if frame_end < clip.frame_duration or frame_start > 1:
        log.append(("WARNING", f"the camera covers clip frames {frame_start}..{frame_end} "
                    "only: the capture is limited to them"))
    doc = {
        "format": CAPTURE_FORMAT,
        "video": {"path": _video_path(clip, capture_path), "width": width, "height": height,
                  "fps": _fps(scene, clip), "frame_start": frame_start,
                  "frame_end": frame_end, **_rotation(clip)},
        "camera": camera,
        "actors": [_export_actor(clip, a, lens, frame_start, frame_end, log) for a in actors],
    }
    log += [w for w in camera_io.camera_warnings(scene, clip, settings, actors)
            if w[0] == "WARNING"]
    return validate(doc), log


def _rotation(clip):
    """``{"rotation_deg": r}`` for a movie that records a display rotation (a phone's
    portrait clip): the turn Blender applied to show it, which the tracker must apply to
    the file's frames too (``camera_io.shown_rotation``); ``{}`` for other clips."""
    shown = camera_io.shown_rotation(clip)
    return {} if shown is None else {"rotation_deg": shown}


def _fps(scene, clip):
    return float(clip.fps) if clip.fps > 0 else scene.render.fps / scene.render.fps_base


def _video_path(clip, capture_path):
    import bpy

    path = bpy.path.abspath(clip.filepath, library=clip.library)
    if capture_path:
        try:
            folder = os.path.dirname(os.path.abspath(capture_path))
            return os.path.relpath(path, folder).replace(os.sep, "/")
        except ValueError:  # another drive on Windows
            pass
    return path


def tracking_object(clip, name):
    """The clip's tracking object called ``name``, or None."""
    return next((o for o in clip.tracking.objects if o.name == name), None)


def _export_actor(clip, actor, lens, frame_start, frame_end, log):
    where = f"actor '{actor.name}'"
    obj = tracking_object(clip, actor.name)
    if obj is None:
        raise CaptureError(f"{where}: the clip has no tracking object of that name: "
                           "rename the actor or the tracking object")
    keyframes = sorted({k.frame for k in actor.keyframes})
    outside = [f for f in keyframes if not frame_start <= f <= frame_end]
    if outside:
        raise CaptureError(f"{where}: keyframe {outside[0]} is outside the frames "
                           f"{frame_start}..{frame_end} the camera covers")
    observations = _export_observations(clip, obj, set(keyframes), lens,
                                        frame_start, frame_end, actor.name)
    bone_directions = {}
    for key in actor.keyframes:
        hints = {h.bone: h.direction for h in key.bone_directions}
        if hints:
            bone_directions.setdefault(str(key.frame), {}).update(hints)
    contacts = []
    proposed = sum(1 for c in actor.contacts if c.is_proposed)
    if proposed:
        log.append(("WARNING", f"{where}: {proposed} proposed contact(s) not accepted are left "
                    "out: accept or remove them in VideoMocap > Contacts"))
    for c in actor.contacts:
        if c.is_proposed:
            continue
        item = {"kind": c.kind, "start": c.start, "end": c.end}
        if c.kind == "distance":
            item["points"] = [c.point, c.point_b]
        else:
            item["point"] = c.point
        contacts.append(item)
    soles = {k: float(v) for k, v in (("ankle", actor.heel_height_m), ("toe", actor.ball_height_m)) if v > 0}
    # a measured height already includes the shoe: its lift is not written beside it
    lift = {k: float(v) for k, v in (("ankle", actor.heel_lift_m), ("toe", actor.ball_lift_m))
            if v > 0 and k not in soles}
    doc = {
        "name": actor.name,
        "mass_kg": float(actor.mass_kg),
        "height_m": float(actor.height_m) if actor.height_m > 0 else None,
        "keyframes": keyframes,
        "observations": observations,
        "bone_directions": bone_directions,
        "contacts": contacts,
        "track_points": [p for p in names.POINTS if p in actor.track_points],
        "annotation_sigma_px": float(actor.annotation_sigma_px),
        "pose_prior": actor.pose_prior,
    }
    if soles:
        doc["sole_heights_m"] = soles
    if lift:
        doc["footwear_lift_m"] = lift
    return doc


def _export_observations(clip, obj, keyframes, lens, frame_start, frame_end, actor_name):
    width, height = camera_io.clip_size(clip)
    rows = []  # (frame, point index, co x, co y, keyed, weight)
    for track in obj.tracks:
        index = names.POINT_INDEX.get(track.name)
        if index is None:
            continue
        weights = marker_weights.weights_of(clip, actor_name, track.name)
        ox, oy = track.offset
        for m in track.markers:
            if not m.mute and frame_start <= m.frame <= frame_end:
                w = 1.0 if m.is_keyed else weights.get(m.frame, 1.0)
                rows.append((m.frame, index, m.co[0] + ox, m.co[1] + oy, m.is_keyed, w))
    rows.sort(key=lambda r: (r[0], r[1]))
    if not rows:
        return []
    uv = conv.markers_to_capture_uv([(r[2], r[3]) for r in rows], width, height, lens)
    out = []
    for r, (a, b) in zip(rows, uv):
        o = {"point": names.POINTS[r[1]], "frame": r[0], "uv": [float(a), float(b)],
             "source": ("key" if r[0] in keyframes else "drag") if r[4] else "track"}
        if r[5] != 1.0:
            o["weight"] = r[5]
        out.append(o)
    return out


def write_capture(doc, path):
    """Write a capture dict as JSON, atomically (no half-written file)."""
    formats.write_json_atomic(path, doc)


def read_capture(path):
    """Read and validate a capture file. Raises CaptureError."""
    try:
        return validate(formats.read_json(path))
    except OSError as err:
        raise CaptureError(f"cannot read '{path}': {err.strerror}") from err
    except formats.DocumentError as err:
        raise CaptureError(f"{os.path.basename(path)}: {err}") from err


# ---------------------------------------------------------------- import

def import_capture(scene, clip, doc):
    """Write a capture dict into ``clip``: tracking objects, tracks and markers
    of its actors, the actors' properties, and the camera
    (:func:`camera_io.write_camera`). Returns a log of ``(level, message)``.

    Tracks named by points of an imported actor are replaced by the
    document's observations (a point without observations gets all its
    markers muted); other tracks, objects and actors are left alone.
    Everything is checked first: on CaptureError nothing has changed.
    """
    doc = validate(doc)
    log = []
    plan = _plan_import(clip, doc, log)
    for actor, markers in zip(doc["actors"], plan):
        _import_actor(clip, actor, markers)
    log += camera_io.write_camera(scene, clip, scene.videomocap, doc["camera"])
    return log


def _plan_import(clip, doc, log):
    """Check ``doc`` against ``clip``; return per actor {point: {frame: (co, keyed)}}."""
    width, height = camera_io.clip_size(clip)
    video = doc["video"]
    if (video["width"], video["height"]) != (width, height):
        raise CaptureError(f"video.width, video.height: {video['width']}x{video['height']} "
                           f"differ from clip '{clip.name}' ({width}x{height}): import into "
                           "the clip the capture was made on")
    try:
        lens = conv.lens_from_tracking_camera(clip.tracking.camera, width, height)
    except ValueError as err:
        raise CaptureError(str(err)) from err
    # the markers are distorted with the intrinsics the import is about to set
    camera = doc["camera"]
    cx, cy = camera.get("principal_px") or (0.5 * width, 0.5 * height)
    lens = lens._replace(focal=camera.get("focal_px") or lens.focal,
                         principal=np.array([cx, height - cy], dtype=float))
    seen, plan = set(), []
    for i, actor in enumerate(doc["actors"]):
        name = actor["name"]
        if not name or len(name.encode("utf-8")) > 63 or name in seen:
            raise CaptureError(f"actors[{i}].name: {name!r} is empty, longer than 63 bytes "
                               "or used twice: tracking object names must be unique")
        seen.add(name)
        obs = actor.get("observations") or []
        if any(o.get("weight", 1.0) != 1.0 for o in obs if o.get("source", "key") != "track"):
            log.append(("WARNING", f"actors[{i}].observations: weights of placed (key, drag) "
                        "points are not kept in Blender: they weigh 1"))
        try:
            co = conv.capture_uv_to_markers([o["uv"] for o in obs], width, height, lens)
        except ValueError as err:
            raise CaptureError(f"actors[{i}].observations: {err}") from err
        markers = {}
        for j, (o, c) in enumerate(zip(obs, co)):
            frames = markers.setdefault(o["point"], {})
            if o["frame"] in frames:
                raise CaptureError(f"actors[{i}].observations[{j}]: {o['point']} is observed "
                                   f"twice at frame {o['frame']}")
            frames[o["frame"]] = (tuple(map(float, c)), o.get("source", "key") != "track",
                                  float(o.get("weight", 1.0)))
        plan.append(markers)
    return plan


def _import_actor(clip, actor, markers):
    obj = tracking_object(clip, actor["name"]) or clip.tracking.objects.new(actor["name"])
    tracks = {t.name: t for t in obj.tracks}
    # the tracker's confidences of the imported "track" observations replace the old ones
    marker_weights.replace_weights(clip, actor["name"], {
        point: {f: w for f, (_, keyed, w) in markers.get(point, {}).items() if not keyed}
        for point in names.POINTS})
    for point in names.POINTS:
        frames = markers.get(point)
        track = tracks.get(point)
        if not frames:
            for m in (track.markers if track else ()):
                m.mute = True
            continue
        if track is None:
            track = obj.tracks.new(name=point, frame=min(frames))
        ox, oy = track.offset
        for frame, ((x, y), keyed, _) in sorted(frames.items()):
            m = track.markers.insert_frame(frame, co=(x - ox, y - oy))
            m.mute = False
            m.is_keyed = keyed
        for frame in [m.frame for m in track.markers if m.frame not in frames]:
            track.markers.delete_frame(frame)
    _write_actor_properties(clip, actor)


def _write_actor_properties(clip, actor):
    actors = clip.videomocap.actors
    prop = next((a for a in actors if a.name == actor["name"]), None)
    if prop is None:
        prop = actors.add()
        prop.name = actor["name"]
    prop.mass_kg = actor.get("mass_kg") or 70.0
    prop.height_m = actor.get("height_m") or 0.0
    sigma = actor.get("annotation_sigma_px")
    prop.annotation_sigma_px = 2.0 if sigma is None else float(sigma)
    prop.pose_prior = actor.get("pose_prior") or "learnt"
    soles = actor.get("sole_heights_m") or {}
    prop.heel_height_m = float(soles.get("ankle") or 0.0)
    prop.ball_height_m = float(soles.get("toe") or 0.0)
    lift = actor.get("footwear_lift_m") or {}
    prop.heel_lift_m = float(lift.get("ankle") or 0.0)
    prop.ball_lift_m = float(lift.get("toe") or 0.0)
    prop.keyframes.clear()
    hints = actor.get("bone_directions") or {}
    for frame in sorted(set(actor.get("keyframes") or []) | {int(f) for f in hints}):
        key = prop.keyframes.add()
        key.frame = frame
        for bone, direction in (hints.get(str(frame)) or {}).items():
            hint = key.bone_directions.add()
            hint.bone, hint.direction = bone, direction
    prop.contacts.clear()
    for c in actor.get("contacts") or []:
        item = prop.contacts.add()
        item.kind, item.start, item.end = c["kind"], c["start"], c["end"]
        if c["kind"] == "distance":
            item.point, item.point_b = c["points"]
        else:
            item.point = c["point"]
    prop.track_points = set(actor.get("track_points") or ())
