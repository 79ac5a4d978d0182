"""Validate a capture document and build its :class:`Capture`.

Every rule of ``shared/formats`` (and a few consistency rules it implies) is
checked here; the first violation raises :class:`DocumentError` naming the
field's JSON path and how to fix it.
"""

import math

import numpy as np

from ..names import (BONE_DIRECTIONS, BONES, CONTACT_KINDS, FOOT_CONTACT_POINTS,
                     OBSERVATION_SOURCES, POINT_INDEX, POINTS)
from ._fields import (DOCUMENT, extra_fields, is_number, field, get_frame_key, get_int, get_list,
                      get_name, get_number, get_object, get_str, item, key, require, show)
from .camera import parse_camera
from .capture import CAPTURE_FORMAT, Actor, Capture, Contact, Observations, Video
from .errors import DocumentError

__all__ = ["parse_capture", "check_format"]

_TOP = ("format", "video", "camera", "actors")
_VIDEO = ("path", "width", "height", "fps", "frame_start", "frame_end", "rotation_deg")
VIDEO_ROTATIONS = (0, 90, 180, 270)
_ACTOR = ("name", "mass_kg", "height_m", "keyframes", "observations", "bone_directions",
          "contacts", "track_points", "annotation_sigma_px",
          "pose_prior", "sole_heights_m", "footwear_lift_m")
SOLE_KEYS = ("ankle", "toe")
# a heel this high is a stilt, not a shoe: a unit mistake (centimetres)
MAX_SOLE_HEIGHT_M = 0.4
# footwear lifting a foot more than this above the bare foot is a platform
# whose heights the user should give outright (sole_heights_m)
MAX_FOOTWEAR_LIFT_M = 0.2
POSE_PRIORS = ("learnt", "minimal")
_FORMATS = {"videomocap.capture/1": "capture", "videomocap.result/1": "result"}


def check_format(doc, expected):
    """Check the ``format`` field of a top-level document object.

    Parameters
    ----------
    doc : object
        The parsed JSON.
    expected : str
        The format this reader knows, e.g. ``"videomocap.capture/1"``.
    """
    get_object(doc, DOCUMENT, "a JSON object at the top level")
    fmt = require(doc, "format", "", f'the document must start with "format": "{expected}"')
    if fmt == expected:
        return
    if fmt in _FORMATS:
        raise DocumentError("format", f"this is a {_FORMATS[fmt]} document ({show(fmt)}); "
                                      f"expected a {_FORMATS[expected]} ({show(expected)})")
    raise DocumentError("format", f"unknown format {show(fmt)}; this reader knows {show(expected)}")


def _frame(value, path, video):
    f = get_int(value, path)
    if not video.frame_start <= f <= video.frame_end:
        raise DocumentError(path, f"frame {f} is outside the video range {video.frame_start}..{video.frame_end}; "
                                  "extend video.frame_start/frame_end or remove the entry")
    return f


def _parse_video(doc):
    obj = get_object(require(doc, "video", "", "image size, fps and frame range"), "video")
    path = obj.get("path")
    if path is not None:
        path = get_str(path, "video.path", "a file path or null")
    width = get_int(require(obj, "width", "video", "image width in pixels"), "video.width", positive=True)
    height = get_int(require(obj, "height", "video", "image height in pixels"), "video.height", positive=True)
    fps = get_number(require(obj, "fps", "video", "frames per second"), "video.fps", positive=True)
    start = get_int(require(obj, "frame_start", "video", "first frame number"), "video.frame_start")
    end = get_int(require(obj, "frame_end", "video", "last frame number"), "video.frame_end")
    if end < start:
        raise DocumentError("video.frame_end", f"frame_end {end} is before frame_start {start}")
    rotation = obj.get("rotation_deg")
    if rotation is not None:
        rotation = get_int(rotation, "video.rotation_deg")
        if rotation not in VIDEO_ROTATIONS:
            raise DocumentError("video.rotation_deg", f"expected one of 0, 90, 180, 270 (degrees clockwise from the "
                                                      f"file's stored frames), got {show(rotation)}")
    return Video(path, width, height, fps, start, end, extra_fields(obj, _VIDEO), rotation)


def _parse_keyframes(value, path, video):
    frames = [_frame(v, item(path, i), video) for i, v in enumerate(get_list(value, path, "a list of frames"))]
    seen = {}
    for i, f in enumerate(frames):
        if f in seen:
            raise DocumentError(item(path, i), f"keyframe {f} is listed twice (also {item(path, seen[f])}); "
                                               "remove the duplicate")
        seen[f] = i
    if len(frames) < 2:
        raise DocumentError(path, f"at least two keyframes are needed (the first and last frame to "
                                  f"reconstruct), got {len(frames)}")
    return sorted(frames)


def _parse_observations(value, path, video):
    rows = get_list(value, path, "a list of observations")
    n = len(rows)
    frame = np.empty(n, np.int64)
    point = np.empty(n, np.int64)
    uv = np.empty((n, 2))
    source = np.empty(n, "<U5")
    weight = np.ones(n)
    seen = {}
    w, h = video.width, video.height
    for i, row in enumerate(rows):
        p = item(path, i)
        obj = get_object(row, p, 'an observation {"point", "frame", "uv", "source"}')
        name = get_name(require(obj, "point", p, "a point name"), field(p, "point"), POINTS, "point")
        f = _frame(require(obj, "frame", p), field(p, "frame"), video)
        xy = obj.get("uv")
        if (not isinstance(xy, list) or len(xy) != 2
                or not all(is_number(c) and math.isfinite(c) for c in xy)):
            if "uv" not in obj:
                require(obj, "uv", p, "[u, v] in pixels")
            raise DocumentError(field(p, "uv"), f"expected 2 finite numbers, got {show(xy)}")
        if not (0 <= xy[0] <= w and 0 <= xy[1] <= h):
            raise DocumentError(field(p, "uv"), f"{show(xy)} is outside the {w}x{h} image "
                                                f"(0 <= u <= {w}, 0 <= v <= {h}, pixels from the top-left); "
                                                "from Blender marker coordinates use u = x * width, "
                                                "v = (1 - y) * height")
        src = require(obj, "source", p, "one of " + ", ".join(OBSERVATION_SOURCES))
        if src not in OBSERVATION_SOURCES:
            raise DocumentError(field(p, "source"), f"expected one of {', '.join(OBSERVATION_SOURCES)}, "
                                                    f"got {show(src)}")
        if "weight" in obj:
            weight[i] = get_number(obj["weight"], field(p, "weight"), positive=True)
        k = (f, name, src)
        if k in seen:
            raise DocumentError(p, f"duplicate observation of {name} at frame {f} from {src} "
                                   f"(also {item(path, seen[k])}); keep one")
        seen[k] = i
        frame[i], point[i], uv[i], source[i] = f, POINT_INDEX[name], xy, src
    return Observations(frame, point, uv, source, weight)


def _parse_bone_directions(value, path, video):
    out = {}
    for k, per_bone in get_object(value, path, "an object {frame: {bone: direction}}").items():
        p = key(path, k)
        f = get_frame_key(k, path)
        _frame(f, p, video)
        if f in out:
            raise DocumentError(p, f"frame {f} is given twice; merge the entries")
        bones = {}
        for bone, direction in get_object(per_bone, p, "an object {bone: direction}").items():
            get_name(bone, key(p, bone), BONES, "bone")
            if direction not in BONE_DIRECTIONS:
                raise DocumentError(key(p, bone), f"expected one of {', '.join(BONE_DIRECTIONS)}, "
                                                  f"got {show(direction)}")
            bones[bone] = direction
        out[f] = bones
    return dict(sorted(out.items()))


def _parse_contact(value, path, video):
    obj = get_object(value, path, 'a contact {"kind", "point" or "points", "start", "end"}')
    kind = require(obj, "kind", path, "one of " + ", ".join(CONTACT_KINDS))
    if kind not in CONTACT_KINDS:
        raise DocumentError(field(path, "kind"), f"expected one of {', '.join(CONTACT_KINDS)}, got {show(kind)}")
    if kind == "distance":
        if "point" in obj:
            raise DocumentError(field(path, "point"), 'a distance contact names two "points", not one "point"')
        pts = get_list(require(obj, "points", path, "two point names"), field(path, "points"),
                       "a list of two point names")
        if len(pts) != 2:
            raise DocumentError(field(path, "points"), f"a distance contact needs exactly 2 points, got {len(pts)}")
        points = tuple(get_name(v, item(field(path, "points"), i), POINTS, "point") for i, v in enumerate(pts))
        if points[0] == points[1]:
            raise DocumentError(field(path, "points"), f"the two points must differ, got {points[0]} twice")
    else:
        if "points" in obj:
            raise DocumentError(field(path, "points"), f'a {kind} contact names one "point", not "points"')
        name = get_name(require(obj, "point", path, "a point name"), field(path, "point"), POINTS, "point")
        if kind == "ground" and name not in FOOT_CONTACT_POINTS:
            raise DocumentError(field(path, "point"),
                                f"a ground contact is a foot sole, under one of {', '.join(FOOT_CONTACT_POINTS)}; "
                                f'got {name}: use kind "fixed" for a hand or another point resting on something')
        points = (name,)
    start = _frame(require(obj, "start", path, "first frame in contact"), field(path, "start"), video)
    end = _frame(require(obj, "end", path, "last frame in contact"), field(path, "end"), video)
    if end < start:
        raise DocumentError(field(path, "end"), f"end {end} is before start {start}; the range is start..end inclusive")
    return Contact(kind, points, start, end)


def _parse_track_points(value, path):
    out = []
    for i, v in enumerate(get_list(value, path, "a list of point names")):
        name = get_name(v, item(path, i), POINTS, "point")
        if name in out:
            raise DocumentError(item(path, i), f"{name} is listed twice; remove the duplicate")
        out.append(name)
    return out


def _parse_actor(value, path, video):
    obj = get_object(value, path, "an actor object")
    name = get_str(require(obj, "name", path, "the actor's name"), field(path, "name"))
    mass = get_number(require(obj, "mass_kg", path, "body mass in kg"), field(path, "mass_kg"), positive=True)
    height = obj.get("height_m")
    if height is not None:
        height = get_number(height, field(path, "height_m"), positive=True)
    keyframes = _parse_keyframes(require(obj, "keyframes", path, "at least two frames"),
                                 field(path, "keyframes"), video)
    obs = _parse_observations(obj.get("observations", []), field(path, "observations"), video)
    dirs = _parse_bone_directions(obj.get("bone_directions") or {}, field(path, "bone_directions"), video)
    contacts = [_parse_contact(c, item(field(path, "contacts"), i), video)
                for i, c in enumerate(get_list(obj.get("contacts", []), field(path, "contacts")))]
    track = _parse_track_points(obj.get("track_points", []), field(path, "track_points"))
    sigma = obj.get("annotation_sigma_px")
    if sigma is not None:
        sigma = get_number(sigma, field(path, "annotation_sigma_px"))
        if sigma < 0:
            raise DocumentError(field(path, "annotation_sigma_px"),
                                f"expected a non-negative number of pixels, got {show(sigma)}")
    prior = obj.get("pose_prior")
    if prior is not None and prior not in POSE_PRIORS:
        raise DocumentError(field(path, "pose_prior"),
                            f"expected one of {', '.join(map(show, POSE_PRIORS))}, got {show(prior)}")
    soles = _parse_sole_heights(obj.get("sole_heights_m"), field(path, "sole_heights_m"))
    lift = _parse_footwear_lift(obj.get("footwear_lift_m"), field(path, "footwear_lift_m"))
    both = sorted(set(soles or {}) & set(lift or {}))
    if both:
        raise DocumentError(field(path, "footwear_lift_m"),
                            f"{show(both[0])} is given in sole_heights_m too, which already includes the "
                            f"footwear; give that sole either as a height or as a lift, not both")
    return Actor(name, mass, height, keyframes, obs, dirs, contacts, track, extra_fields(obj, _ACTOR),
                 annotation_sigma_px=sigma, pose_prior=prior, sole_heights_m=soles, footwear_lift_m=lift)


def _parse_sole_heights(value, path):
    return _parse_per_sole(value, path, lambda h: 0.0 < h <= MAX_SOLE_HEIGHT_M,
                           f"a height in metres above 0 and at most {MAX_SOLE_HEIGHT_M:g}")


def _parse_footwear_lift(value, path):
    return _parse_per_sole(value, path, lambda h: 0.0 <= h <= MAX_FOOTWEAR_LIFT_M,
                           f"a lift in metres from 0 to {MAX_FOOTWEAR_LIFT_M:g} (higher footwear: "
                           "give sole_heights_m)")


def _parse_per_sole(value, path, valid, expected):
    """``{"ankle": m, "toe": m}`` (either key optional) with each value ``valid``; None
    when absent or empty."""
    if value is None:
        return None
    obj = get_object(value, path)
    unknown = sorted(set(obj) - set(SOLE_KEYS))
    if unknown:
        raise DocumentError(path, f"unknown key {show(unknown[0])}; expected {' and/or '.join(map(show, SOLE_KEYS))}")
    out = {}
    for k in SOLE_KEYS:
        if obj.get(k) is None:
            continue
        h = get_number(obj[k], field(path, k))
        if not valid(h):
            raise DocumentError(field(path, k), f"expected {expected}, got {show(h)}")
        out[k] = float(h)
    return out or None


def parse_capture(doc, base_dir="."):
    """Validate a capture document and return its :class:`Capture`.

    Parameters
    ----------
    doc : dict
        The parsed JSON of a ``videomocap.capture/1`` document.
    base_dir : str
        Folder a relative ``video.path`` is relative to (the capture file's).

    Returns
    -------
    Capture

    Raises
    ------
    DocumentError
        The first field that breaks the format, with its JSON path.
    """
    check_format(doc, CAPTURE_FORMAT)
    video = _parse_video(doc)
    camera_doc = doc.get("camera")
    camera = parse_camera({} if camera_doc is None else camera_doc, "camera", image_size=(video.width, video.height),
                          frame_range=(video.frame_start, video.frame_end),
                          required_frames=video.frames)
    actors_raw = get_list(require(doc, "actors", "", "a list of actors"), "actors", "a list of actors")
    if not actors_raw:
        raise DocumentError("actors", "at least one actor is needed")
    actors, names = [], {}
    for i, a in enumerate(actors_raw):
        actor = _parse_actor(a, item("actors", i), video)
        if actor.name in names:
            raise DocumentError(field(item("actors", i), "name"),
                                f"duplicate actor name {show(actor.name)} (also actors[{names[actor.name]}]); "
                                "names must be unique")
        names[actor.name] = i
        actors.append(actor)
    return Capture(video, camera, actors, str(base_dir), extra_fields(doc, _TOP))
