"""The annotated skeleton drawn over the frame in the Clip Editor.

A draw handler (``SpaceClipEditor.draw_handler_add``, image region,
``POST_PIXEL``) draws, at the current frame, each actor's enabled markers of
skeleton points as dots and the bones between them as lines:

* bone colour = its direction hint at this keyframe (after the paper's
  figure 2, in three colour-blind-safe colours): orange = parent end nearer
  the camera, blue = child end nearer, green = parallel to the image; light
  grey = no hint (or not a keyframe);
* dot colour = the actor's colour; a keyed marker (placed by hand) is drawn
  larger than a tracked one;
* names: of the selected points (and the point to place next while Place
  Joints runs), of all, or none (``scene.videomocap.overlay_labels``);
* a legend of the colours, the actor and the keyframe's progress in the
  bottom-left corner;
* the scene lines a static camera's focal length is measured from
  (:mod:`.scene_lines`), direction A reddish purple, B yellow, each named.

Markers map to the region through its View2D, which the Clip Editor keeps in
frame units (0..1 across the frame, y up) whatever the zoom and pan. Only reads data; draws nothing
in background mode (Blender never calls draw handlers there).
"""

import math

import bpy
import blf
import gpu
from gpu_extras.batch import batch_for_shader

from ..solvers import names
from . import annotation as ann
from . import scene_lines
from .operators.placement_ops import marker_to_region, placement_state

# Okabe-Ito colours: distinguishable with the common colour-vision deficiencies.
HINT_COLORS = {
    "parent_closer": (0.90, 0.62, 0.00),
    "child_closer": (0.34, 0.71, 0.91),
    "parallel": (0.00, 0.72, 0.52),
    None: (0.85, 0.85, 0.85),
}
HINT_LABELS = {
    "parent_closer": "parent end nearer",
    "child_closer": "child end nearer",
    "parallel": "parallel to image",
    None: "no hint",
}
LINE_COLORS = {"A": (0.80, 0.47, 0.65), "B": (0.94, 0.89, 0.26)}
_OUTLINE = (0.0, 0.0, 0.0)
_NEXT_COLOR = (1.0, 0.45, 0.75)
_INACTIVE_ALPHA = 0.45

_handle = None


def _ui_scale():
    return bpy.context.preferences.system.ui_scale


def _lines(segments, color, width, region):
    if not segments:
        return
    shader = gpu.shader.from_builtin('POLYLINE_UNIFORM_COLOR')
    coords = [c for seg in segments for c in seg]
    batch = batch_for_shader(shader, 'LINES', {"pos": coords})
    shader.bind()
    shader.uniform_float("viewportSize", (region.width, region.height))
    shader.uniform_float("lineWidth", width)
    shader.uniform_float("color", color)
    batch.draw(shader)


_CIRCLE = [(math.cos(2 * math.pi * i / 16), math.sin(2 * math.pi * i / 16)) for i in range(16)]


def _points(coords, color, size):
    """Round dots of diameter ``size`` px (triangles: Blender 4.2-4.4 have no
    round-point shader)."""
    if not coords:
        return
    r = 0.5 * size
    tris = []
    for x, y in coords:
        ring = [(x + r * c, y + r * s) for c, s in _CIRCLE]
        for i in range(len(ring)):
            tris += [(x, y), ring[i], ring[(i + 1) % len(ring)]]
    shader = gpu.shader.from_builtin('UNIFORM_COLOR')
    batch = batch_for_shader(shader, 'TRIS', {"pos": tris})
    shader.bind()
    shader.uniform_float("color", color)
    batch.draw(shader)


def _box(x0, y0, x1, y1, color):
    shader = gpu.shader.from_builtin('UNIFORM_COLOR')
    batch = batch_for_shader(shader, 'TRIS', {"pos": [(x0, y0), (x1, y0), (x1, y1),
                                                      (x0, y0), (x1, y1), (x0, y1)]})
    shader.bind()
    shader.uniform_float("color", color)
    batch.draw(shader)


def _text(x, y, text, color, size):
    font = 0
    blf.size(font, size)
    blf.color(font, *color)
    blf.enable(font, blf.SHADOW)
    blf.shadow(font, 3, 0.0, 0.0, 0.0, 0.9)
    blf.shadow_offset(font, 1, -1)
    blf.position(font, x, y, 0)
    blf.draw(font, text)
    blf.disable(font, blf.SHADOW)


def _text_width(text, size):
    blf.size(0, size)
    return blf.dimensions(0, text)[0]


def skeleton_geometry(clip, actor, frame, to_region):
    """What the overlay draws for one actor at one clip frame.

    Returns ``(points, bones, key)``: ``points`` = ``{point: (x, y, keyed,
    selected)}`` in region pixels, ``bones`` = ``[(bone, (x0, y0), (x1, y1),
    hint), ...]`` for bones with both ends shown, ``key`` the keyframe at
    ``frame`` or None. ``to_region(co) -> (x, y)`` maps marker coordinates.
    """
    obj = ann.tracking_object(clip, actor.name)
    points = {}
    if obj is not None:
        for track in obj.tracks:
            if track.name not in names.POINT_INDEX:
                continue
            m = track.markers.find_frame(frame, exact=True)
            if m is None or m.mute:
                continue
            ox, oy = track.offset
            x, y = to_region((m.co[0] + ox, m.co[1] + oy))
            points[track.name] = (x, y, m.is_keyed, track.select)
    i = ann.find_keyframe(actor, frame)
    key = actor.keyframes[i] if i >= 0 else None
    hints = {h.bone: h.direction for h in key.bone_directions} if key is not None else {}
    bones = [(b, points[a][:2], points[c][:2], hints.get(b))
             for b, (a, c) in names.BONE_ENDS.items() if a in points and c in points]
    return points, bones, key


def line_geometry(clip, frame, to_region):
    """The scene lines at ``frame``: ``[(direction, name, (x0, y0), (x1, y1)), ...]`` in
    region pixels (complete lines only; ``to_region`` as for :func:`skeleton_geometry`)."""
    lines = scene_lines.read_line_markers(clip, frame, strict=False)
    return [(d, f"{d}{n}", tuple(to_region(a)), tuple(to_region(b)))
            for d in scene_lines.DIRECTIONS for n, (a, b) in sorted(lines[d].items())]


def _draw_lines(region, clip, frame, scale):
    geometry = line_geometry(clip, frame, lambda co: marker_to_region(region, co))
    if not geometry:
        return
    _lines([(p, q) for _, _, p, q in geometry], (*_OUTLINE, 0.8), 4.0 * scale, region)
    for d in scene_lines.DIRECTIONS:
        _lines([(p, q) for dd, _, p, q in geometry if dd == d], (*LINE_COLORS[d], 1.0), 2.0 * scale, region)
    size = int(12 * scale)
    for d, name, p, q in geometry:
        _text(0.5 * (p[0] + q[0]) + 6 * scale, 0.5 * (p[1] + q[1]), name, (*LINE_COLORS[d], 1.0), size)


def _draw_actor(region, clip, actor, frame, active, labels, scale):
    def to_region(co):
        return marker_to_region(region, co)

    points, bones, key = skeleton_geometry(clip, actor, frame, to_region)
    alpha = 1.0 if active else _INACTIVE_ALPHA
    width = (3.0 if active else 2.0) * scale
    _lines([(p, q) for _, p, q, _ in bones], (*_OUTLINE, 0.8 * alpha), width + 2.0 * scale,
           region)
    for hint, color in HINT_COLORS.items():
        segs = [(p, q) for _, p, q, d in bones if d == hint]
        _lines(segs, (*color, alpha), width, region)
    keyed = [(x, y) for x, y, k, _ in points.values() if k]
    tracked = [(x, y) for x, y, k, _ in points.values() if not k]
    dot = (9.0 if active else 7.0) * scale
    _points(keyed + tracked, (*_OUTLINE, alpha), dot + 3.0 * scale)
    _points(keyed, (*actor.color, alpha), dot)
    _points(tracked, (*actor.color, alpha), dot * 0.6)
    nxt = placement_state.get("point") if active and \
        placement_state.get("clip") == clip.name and \
        placement_state.get("actor") == actor.name else None
    size = int(12 * scale)
    for p, (x, y, _keyed, selected) in points.items():
        if labels == 'ALL' or (labels == 'SELECTED' and (selected or p == nxt)):
            _text(x + 7 * scale, y + 5 * scale, p, (1.0, 1.0, 1.0, alpha), size)
    if nxt is not None and nxt in points:
        x, y = points[nxt][:2]
        _points([(x, y)], (*_NEXT_COLOR, 1.0), dot + 8.0 * scale)
        _points([(x, y)], (*actor.color, 1.0), dot)
    return points, key


def _draw_legend(region, actor, key, n_points, scale):
    size = int(11 * scale)
    line = 16 * scale
    x0, y = 12 * scale, 44 * scale  # above the frame strip and the last-operator panel
    rows = [(HINT_COLORS[d], HINT_LABELS[d]) for d in (None, "parallel", "child_closer",
                                                        "parent_closer")]
    for color, label in rows:
        _lines([((x0, y + 4 * scale), (x0 + 22 * scale, y + 4 * scale))], (*color, 1.0),
               4.0 * scale, region)
        _text(x0 + 30 * scale, y, label, (1.0, 1.0, 1.0, 1.0), size)
        y += line
    _text(x0, y, "Bone direction:", (1.0, 1.0, 1.0, 1.0), size)
    y += line * 1.3
    if actor is not None:
        state = (f"keyframe {key.frame}: {n_points}/{len(names.POINTS)} points, "
                 f"{len(key.bone_directions)} hints") if key is not None else \
            f"not a keyframe: {n_points} points"
        _text(x0, y, f"{actor.name} - {state}", (*actor.color, 1.0), size)


def draw_overlay():
    """The draw handler: the skeletons over the Clip Editor's image."""
    context = bpy.context
    space, region, scene = context.space_data, context.region, context.scene
    if space is None or space.type != 'CLIP_EDITOR' or space.view != 'CLIP' \
            or region is None or region.type != 'WINDOW' or space.clip is None:
        return
    settings = getattr(scene, "videomocap", None)
    clip = space.clip
    if settings is None or not settings.show_overlay or not clip.size[0]:
        return
    frame = ann.current_clip_frame(scene, clip)
    data = clip.videomocap
    active = ann.active_actor(clip)
    scale = _ui_scale()
    gpu.state.blend_set('ALPHA')
    try:
        if settings.camera_mode in ("STATIC_UNKNOWN_FOCAL", "STATIC_KNOWN"):
            _draw_lines(region, clip, frame, scale)
        order = [a for a in data.actors if a != active] + ([active] if active else [])
        shown = None
        for actor in order:
            if actor != active and not settings.overlay_all_actors:
                continue
            points, key = _draw_actor(region, clip, actor, frame, actor == active,
                                      settings.overlay_labels, scale)
            if actor == active:
                shown = (points, key)
        if placement_state.get("clip") == clip.name and placement_state.get("mouse"):
            mx, my = placement_state["mouse"]
            text, size = f"click: {placement_state['point']}", int(13 * scale)
            x, y = mx + 16 * scale, my - 22 * scale
            pad = 4 * scale
            _box(x - pad, y - pad, x + _text_width(text, size) + pad, y + size + pad,
                 (0.0, 0.0, 0.0, 0.65))
            _text(x, y, text, (*_NEXT_COLOR, 1.0), size)
        if settings.overlay_legend and data.actors:
            points, key = shown if shown else ({}, None)
            _draw_legend(region, active, key, len(points), scale)
    finally:
        gpu.state.blend_set('NONE')


def register():
    """Add the draw handler (once)."""
    global _handle
    if _handle is None:
        _handle = bpy.types.SpaceClipEditor.draw_handler_add(draw_overlay, (), 'WINDOW',
                                                             'POST_PIXEL')


def unregister():
    """Remove the draw handler."""
    global _handle
    if _handle is not None:
        bpy.types.SpaceClipEditor.draw_handler_remove(_handle, 'WINDOW')
        _handle = None
