"""Capture <-> JSON: :func:`capture_to_dict`, :func:`load_capture`, :func:`save_capture`."""

import os

from ..names import POINTS
from .camera import camera_to_dict
from .capture import CAPTURE_FORMAT
from .capture_parse import parse_capture
from .jsonio import read_json, to_jsonable, write_json_atomic

__all__ = ["capture_to_dict", "load_capture", "save_capture", "validate_capture"]


def _merge(known, extra):
    out = dict(known)
    for k, v in to_jsonable(extra).items():
        out.setdefault(k, v)
    return out


def _rebased_video_path(capture, base_dir):
    path = capture.video.path
    if not path or base_dir is None or os.path.isabs(os.path.expanduser(path)):
        return path
    absolute = capture.video_file()
    try:
        return os.path.relpath(absolute, os.path.abspath(base_dir)).replace(os.sep, "/")
    except ValueError:  # another drive on Windows: no relative path exists
        return absolute


def capture_to_dict(capture, base_dir=None):
    """Return the JSON document (plain dicts, lists, numbers) of ``capture``.

    Parameters
    ----------
    capture : Capture
    base_dir : str, optional
        Folder the document will be saved in: a relative ``video.path`` is
        rewritten relative to it so that it still names the same file.

    Returns
    -------
    dict
        A ``videomocap.capture/1`` document with the spec's field names.
    """
    v = capture.video
    video = _merge({"path": _rebased_video_path(capture, base_dir), "width": int(v.width),
                    "height": int(v.height), "fps": float(v.fps), "frame_start": int(v.frame_start),
                    "frame_end": int(v.frame_end),
                    **({} if v.rotation_deg is None else {"rotation_deg": int(v.rotation_deg)})}, v.extra)
    actors = [_actor_to_dict(a) for a in capture.actors]
    doc = {"format": CAPTURE_FORMAT, "video": video, "camera": camera_to_dict(capture.camera),
           "actors": actors}
    return _merge(doc, capture.extra)


def _actor_to_dict(a):
    o = a.observations
    observations = []
    for f, p, uv, s, w in zip(o.frame.tolist(), o.point.tolist(), o.uv.tolist(), o.source.tolist(),
                              o.weight.tolist()):
        row = {"point": POINTS[p], "frame": f, "uv": uv, "source": s}
        if w != 1.0:
            row["weight"] = w
        observations.append(row)
    contacts = []
    for c in a.contacts:
        row = {"kind": c.kind}
        if c.kind == "distance":
            row["points"] = list(c.points)
        else:
            row["point"] = c.points[0]
        row.update(start=int(c.start), end=int(c.end))
        contacts.append(row)
    known = {
        "name": a.name,
        "mass_kg": float(a.mass_kg),
        "height_m": None if a.height_m is None else float(a.height_m),
        "keyframes": [int(k) for k in a.keyframes],
        "observations": observations,
        "bone_directions": {str(f): dict(d) for f, d in sorted(a.bone_directions.items())},
        "contacts": contacts,
        "track_points": list(a.track_points),
    }
    if a.annotation_sigma_px is not None:
        known["annotation_sigma_px"] = float(a.annotation_sigma_px)
    if a.pose_prior is not None:
        known["pose_prior"] = str(a.pose_prior)
    if a.sole_heights_m:
        known["sole_heights_m"] = {k: float(v) for k, v in a.sole_heights_m.items()}
    if a.footwear_lift_m:
        known["footwear_lift_m"] = {k: float(v) for k, v in a.footwear_lift_m.items()}
    return _merge(known, a.extra)


def validate_capture(capture):
    """Check a capture built in code against the format; return it unchanged.

    Raises
    ------
    DocumentError
        As :func:`parse_capture` would for its document.
    """
    parse_capture(capture_to_dict(capture), capture.base_dir)
    return capture


def load_capture(path):
    """Read, validate and return the capture in the file at ``path``.

    Relative video paths are resolved against the file's folder.

    Raises
    ------
    OSError
        The file cannot be read.
    DocumentError
        The file is not a valid capture.
    """
    return parse_capture(read_json(path), os.path.dirname(os.path.abspath(path)))


def save_capture(path, capture):
    """Validate ``capture`` and write it to ``path`` atomically.

    A relative video path is rewritten relative to the new file's folder.

    Raises
    ------
    DocumentError
        The capture breaks the format; nothing is written.
    """
    folder = os.path.dirname(os.path.abspath(path))
    doc = capture_to_dict(capture, base_dir=folder)
    parse_capture(doc, folder)
    write_json_atomic(path, doc)
