"""Scene lines marked in a clip, for the focal length of a static camera.

A line is two tracks of the tracking object ``LINES_OBJECT``, named
``<direction><n>.start`` and ``<direction><n>.end`` (``A1.start``, ``A1.end``,
``B2.start``...): direction ``A`` and direction ``B`` are two perpendicular
directions of the scene (a floor's lengthwise and crosswise edges, a court's
side and end lines).  They are ordinary markers: place and move them with
Blender's tools.  The camera is static, so a line's marker counts at every
frame from the one it was placed at (the nearest earlier marker, else its
first).  Reading converts through :mod:`.conversions` (undistorted capture
pixels); nothing here edits the actors' annotation.
"""

import re

import numpy as np

from . import conversions as conv
from .capture_io import tracking_object

LINES_OBJECT = "VideoMocap Lines"
DIRECTIONS = ("A", "B")
_NAME = re.compile(r"^([AB])(\d+)\.(start|end)$")


class LinesError(ValueError):
    """The clip's lines cannot be read (missing, half a line)."""


def lines_object(clip):
    """The clip's lines tracking object, or None."""
    return tracking_object(clip, LINES_OBJECT)


def _marker_co(track, frame):
    m = track.markers.find_frame(frame, exact=False)
    if m is None and len(track.markers):
        m = track.markers[0]
    if m is None or m.mute:
        return None
    return (m.co[0] + track.offset[0], m.co[1] + track.offset[1])


def read_line_markers(clip, frame, strict=True):
    """``{direction: {n: (start co, end co)}}`` of the lines at ``frame`` (normalised
    marker coordinates).  A line with one end only raises LinesError naming it, or
    with ``strict`` False is left out."""
    obj = lines_object(clip)
    out = {d: {} for d in DIRECTIONS}
    if obj is None:
        return out
    ends = {}
    for track in obj.tracks:
        m = _NAME.match(track.name)
        if not m:
            continue
        co = _marker_co(track, frame)
        if co is not None:
            ends.setdefault((m.group(1), int(m.group(2))), {})[m.group(3)] = co
    for (d, n), e in sorted(ends.items()):
        if len(e) != 2:
            if not strict:
                continue
            missing = "end" if "start" in e else "start"
            raise LinesError(f"line {d}{n} has no {missing} marker at frame {frame}: place "
                             f"track {d}{n}.{missing}, or delete {d}{n}.{'start' if missing == 'end' else 'end'}")
        out[d][n] = (e["start"], e["end"])
    return out


def line_counts(clip, frame):
    """``(lines of A, lines of B)`` with both ends at ``frame``."""
    lines = read_line_markers(clip, frame, strict=False)
    return len(lines["A"]), len(lines["B"])


def line_names(clip, frame):
    """The names (``A1``, ...) of the complete lines at ``frame``, in :func:`read_lines_px`'s order."""
    lines = read_line_markers(clip, frame, strict=False)
    return tuple([f"{d}{n}" for n in sorted(lines[d])] for d in DIRECTIONS)


def read_lines_px(clip, frame, lens=None):
    """The lines as two arrays (n, 2, 2) of undistorted capture pixels (A, B), each
    direction's in the order of its numbers."""
    width, height = int(clip.size[0]), int(clip.size[1])
    lines = read_line_markers(clip, frame)
    out = []
    for d in DIRECTIONS:
        segs = [lines[d][n] for n in sorted(lines[d])]
        if not segs:
            out.append(np.zeros((0, 2, 2)))
            continue
        co = np.asarray(segs, float).reshape(-1, 2)
        out.append(conv.markers_to_capture_uv(co, width, height, lens).reshape(-1, 2, 2))
    return out[0], out[1]


# Where a new line's ends go (normalised marker coordinates, y up): A lines
# lean left, B lines right, side by side so several stay apart.
_NEW_LINE = {"A": ((0.30, 0.25), (0.42, 0.45)), "B": ((0.70, 0.25), (0.58, 0.45))}


def add_line(clip, direction, frame):
    """Add line ``direction`` + the next free number at ``frame``; its two tracks are
    selected (the others deselected) so G moves them.  Returns the line's name."""
    if direction not in DIRECTIONS:
        raise LinesError(f"direction: expected one of {', '.join(DIRECTIONS)}, got {direction!r}")
    obj = lines_object(clip)
    if obj is None:
        active = clip.tracking.objects.active
        obj = clip.tracking.objects.new(LINES_OBJECT)
        clip.tracking.objects.active = active
    used = {int(m.group(2)) for m in (_NAME.match(t.name) for t in obj.tracks)
            if m and m.group(1) == direction}
    n = next(i for i in range(1, len(used) + 2) if i not in used)
    (x0, y0), (x1, y1) = _NEW_LINE[direction]
    shift = 0.04 * (n - 1)
    shift = shift if direction == "A" else -shift
    for t in obj.tracks:
        t.select = False
    for end, (x, y) in (("start", (x0 + shift, y0)), ("end", (x1 + shift, y1))):
        track = obj.tracks.new(name=f"{direction}{n}.{end}", frame=frame)
        track.markers.insert_frame(frame, co=(min(max(x, 0.02), 0.98), y))
        track.select = True
    return f"{direction}{n}"
