"""Review overlay: the solved skeleton reprojected over the footage (Clip Editor).

A ``POST_PIXEL`` draw handler of the Clip Editor's image region draws, for
each actor of the clip that has a solved result (``solve_apply.review``), at
the current frame:

* the bones and joints of the result as its camera sees them, distorted like
  the footage (``conversions.capture_uv_to_markers``), left side blue, right
  side red, the inactive actors dimmed;
* optionally a line from each enabled 2D marker to its reprojected joint
  (``scene.videomocap_solve.show_error_lines``), the reprojection error;
* a line of text: actor, frame, error at this frame, worst frame;
* the joint Drag Joint hovers or drags (:data:`drag_state`).

:func:`review_geometry` computes what is drawn (marker coordinates) without
the GPU, so it runs in background mode; the handler turns marker coordinates
into region pixels with the region's ``view2d`` (the Clip Editor's view space
is the normalised frame, as markers).

A result imported from a file (File > Import > VideoMocap Result) is scored
against the clip's 2D markers when it is imported with the clip active; when
it was imported before the clip or its annotation was there, the overlay
scores it as soon as it draws that clip: :func:`pending_reviews` finds the
result armatures of the clip's actors that have no errors yet while the clip
holds markers of that actor, and a one-shot timer (ID data cannot be written
while drawing) runs :func:`review_from_clip`, which stores the errors the way
a solve from the panel does (``solve_apply.attach_review``). The Review panel,
Jump to Worst Frame and the ``reprojection_px`` curve then work as after a
solve. Each armature is scored once per state of the clip's markers (how many,
how many enabled).
"""

import json
import math
from dataclasses import dataclass, field

import bpy
import numpy as np

from ..solvers import formats, names
from . import annotation, camera_io, capture_io, solve_apply
from . import conversions as conv

__all__ = ["review_geometry", "ActorGeometry", "drag_state", "clip_observations",
           "pending_reviews", "review_from_clip"]

# Set by the Drag Joint operator while it runs: area (as_pointer), hover, point, co.
drag_state = {}

_BONES = [(names.POINT_INDEX[a], names.POINT_INDEX[b], bone) for bone, (a, b) in
          names.BONE_ENDS.items()]
_LEFT, _RIGHT, _CENTRE = (0.30, 0.65, 1.0), (1.0, 0.35, 0.30), (0.95, 0.95, 0.95)
_ERROR = (1.0, 0.75, 0.1)


def _side(name):
    return _LEFT if name.endswith(".L") else _RIGHT if name.endswith(".R") else _CENTRE


@dataclass
class ActorGeometry:
    """What the overlay draws of one actor at one frame (marker coordinates, 0..1)."""

    actor: str
    active: bool
    frame: int
    joints: np.ndarray                   # (18, 2), NaN where not drawn
    bones: list = field(default_factory=list)    # (co_a, co_b, bone name)
    errors: list = field(default_factory=list)   # (marker co, joint co, point, px)
    frame_error: float = float("nan")    # the stored per-frame error (px)
    worst_frame: int = 0
    worst_error: float = float("nan")


def review_geometry(scene, clip):
    """The overlay's geometry for ``clip`` at the scene's current frame.

    Returns
    -------
    list of ActorGeometry
        One per actor of the clip with a solved pose at this frame; the active
        actor last (drawn on top).
    """
    out = []
    active = annotation.active_actor(clip)
    frame = annotation.current_clip_frame(scene, clip)
    width, height = clip.size
    for actor in clip.videomocap.actors:
        rev = solve_apply.review(solve_apply.result_armature(actor.name))
        if rev is None:
            continue
        co = solve_apply.reprojected_markers(clip, rev, frame)
        if co is None:
            continue
        geo = ActorGeometry(actor.name, actor == active, frame, co)
        for a, b, bone in _BONES:
            if np.all(np.isfinite(co[[a, b]])):
                geo.bones.append((co[a], co[b], bone))
        obj = capture_io.tracking_object(clip, actor.name)
        for point, marker in annotation.point_positions(obj, frame).items():
            j = co[names.POINT_INDEX[point]]
            if np.all(np.isfinite(j)):
                px = float(np.hypot((marker[0] - j[0]) * width, (marker[1] - j[1]) * height))
                geo.errors.append((np.array(marker), j, point, px))
        summary = rev.summary()
        if summary is not None and summary.observed.any():
            i = rev.index(frame)
            geo.frame_error = float(summary.per_frame[i]) if i is not None else float("nan")
            geo.worst_frame = summary.worst_frame
            geo.worst_error = summary.max
        out.append(geo)
    out.sort(key=lambda g: g.active)
    return out


# ---------------------------------------------------------------- imported results

# armature (as_pointer) -> the state it was last scored in (see _score_key)
_scored = {}
_scheduled = set()


def _markers_state(clip, obj):
    markers = [m for t in obj.tracks for m in t.markers]
    return (clip.name_full, len(obj.tracks), len(markers), sum(1 for m in markers if not m.mute))


def _score_key(arm, clip, obj):
    return (arm.get(solve_apply.REVISION_PROP, ""), _markers_state(clip, obj))


def clip_observations(clip, actor_name):
    """The clip's 2D observations of ``actor_name``, as a capture export writes them.

    Returns
    -------
    list of dict
        ``{"point", "frame", "uv" (pixels, undistorted), "source"}``; empty when
        the clip has no tracking object of that name or no enabled marker.
    """
    obj = capture_io.tracking_object(clip, actor_name)
    if obj is None:
        return []
    actor = next((a for a in clip.videomocap.actors if a.name == actor_name), None)
    keyframes = {k.frame for k in actor.keyframes} if actor is not None else set()
    width, height = camera_io.clip_size(clip)
    lens = conv.lens_from_tracking_camera(clip.tracking.camera, width, height)
    # only the observations: the whole capture export may refuse a clip (camera
    # settings, keyframes) whose markers still score a result
    return capture_io._export_observations(clip, obj, keyframes, lens, 1,
                                           int(clip.frame_duration), actor_name)


def pending_reviews(clip):
    """Result armatures of ``clip``'s actors that have review data but no errors,
    while the clip holds markers of that actor not yet scored against."""
    out = []
    for actor in clip.videomocap.actors:
        arm = solve_apply.result_armature(actor.name)
        rev = solve_apply.review(arm)
        if rev is None or rev.errors is not None:
            continue
        obj = capture_io.tracking_object(clip, actor.name)
        if obj is None or len(obj.tracks) == 0:
            continue
        if _scored.get(arm.as_pointer()) == _score_key(arm, clip, obj):
            continue
        out.append(arm)
    return out


def review_from_clip(scene, clip, arm):
    """Score a result armature against ``clip``'s 2D markers and store its errors.

    What a solve from the panel stores (``solve_apply.attach_review``): the
    per-frame errors, the worst frame and the ``reprojection_px`` curve. The
    stored result document is kept; the annotation is only read.

    Returns
    -------
    refine.ReprojectionErrors or None
        None (nothing stored) when no marker of the actor falls on a frame of
        the result.
    """
    rev = solve_apply.review(arm)
    if rev is None:
        return None
    obj = capture_io.tracking_object(clip, rev.actor)
    observations = clip_observations(clip, rev.actor)
    frames = {int(f) for f in rev.frames}
    result = None
    if any(int(o["frame"]) in frames for o in observations):
        doc = json.loads(arm[solve_apply.RESULT_PROP])
        offset = conv.clip_to_scene_frame(clip, 1) - 1
        result = solve_apply.attach_review(arm, doc, observations, offset)
    if obj is not None:
        _scored[arm.as_pointer()] = _score_key(arm, clip, obj)
    return result


def _schedule_review(scene, clip):
    """Run :func:`review_from_clip` for the pending armatures outside drawing."""
    key = (scene.name_full, clip.name_full)
    if key in _scheduled:
        return
    _scheduled.add(key)

    def run():
        _scheduled.discard(key)
        scene_, clip_ = bpy.data.scenes.get(key[0]), bpy.data.movieclips.get(key[1])
        if scene_ is None or clip_ is None:
            return None
        for arm in pending_reviews(clip_):
            try:
                review_from_clip(scene_, clip_, arm)
            except (ValueError, ReferenceError, formats.DocumentError):
                # a result that does not fit the clip: drawn without errors
                obj = capture_io.tracking_object(clip_, solve_apply.review(arm).actor)
                if obj is not None:
                    _scored[arm.as_pointer()] = _score_key(arm, clip_, obj)
        for window in bpy.context.window_manager.windows:
            for area in window.screen.areas:
                if area.type in {'CLIP_EDITOR', 'GRAPH_EDITOR'}:
                    area.tag_redraw()
        return None

    bpy.app.timers.register(run, first_interval=0.0)


# ---------------------------------------------------------------- drawing (UI only)

def _circle(cx, cy, r, n=12):
    tris = []
    for k in range(n):
        a0, a1 = 2 * math.pi * k / n, 2 * math.pi * (k + 1) / n
        tris += [(cx, cy), (cx + r * math.cos(a0), cy + r * math.sin(a0)),
                 (cx + r * math.cos(a1), cy + r * math.sin(a1))]
    return tris


def _draw_lines(shader, region, segments, color, width):
    from gpu_extras.batch import batch_for_shader
    if not segments:
        return
    coords = [p for seg in segments for p in seg]
    batch = batch_for_shader(shader, 'LINES', {"pos": coords})
    shader.bind()
    shader.uniform_float("viewportSize", (region.width, region.height))
    shader.uniform_float("lineWidth", width)
    shader.uniform_float("color", color)
    batch.draw(shader)


def _draw_tris(shader, tris, color):
    from gpu_extras.batch import batch_for_shader
    if not tris:
        return
    batch = batch_for_shader(shader, 'TRIS', {"pos": tris})
    shader.bind()
    shader.uniform_float("color", color)
    batch.draw(shader)


def _text(x, y, text, color=(1, 1, 1, 1), size=13):
    import blf
    font = 0
    blf.size(font, size * bpy.context.preferences.system.ui_scale)
    blf.color(font, *color)
    blf.position(font, x, y, 0)
    blf.draw(font, text)


def draw_review():
    """The Clip Editor draw handler (``POST_PIXEL`` of the image region)."""
    context = bpy.context
    space, region, scene = context.space_data, context.region, context.scene
    if space is None or region is None or scene is None or space.clip is None:
        return
    settings = getattr(scene, "videomocap_solve", None)
    if settings is None or not settings.show_review:
        return
    try:
        if pending_reviews(space.clip):
            _schedule_review(scene, space.clip)
        geometry = review_geometry(scene, space.clip)
    except (ValueError, ReferenceError):
        return
    if not geometry:
        return
    import gpu
    v2d = region.view2d

    def px(co):
        return v2d.view_to_region(float(co[0]), float(co[1]), clip=False)

    lines = gpu.shader.from_builtin('POLYLINE_UNIFORM_COLOR')
    flat = gpu.shader.from_builtin('UNIFORM_COLOR')
    gpu.state.blend_set('ALPHA')
    scale = context.preferences.system.ui_scale
    dragging = drag_state if drag_state.get("area") == context.area.as_pointer() else {}
    for geo in geometry:
        alpha = 1.0 if geo.active else 0.45
        if settings.show_error_lines and geo.active:
            _draw_lines(lines, region, [(px(m), px(j)) for m, j, _, _ in geo.errors],
                        (*_ERROR, 0.9), 1.5 * scale)
        for colour in (_LEFT, _RIGHT, _CENTRE):
            segs = [(px(a), px(b)) for a, b, bone in geo.bones if _side(bone) == colour]
            _draw_lines(lines, region, segs, (*colour, alpha), (3.0 if geo.active else 2.0) * scale)
        for colour in (_LEFT, _RIGHT, _CENTRE):
            tris = []
            for j, name in enumerate(names.POINTS):
                if _side(name) == colour and np.all(np.isfinite(geo.joints[j])):
                    tris += _circle(*px(geo.joints[j]), 3.5 * scale)
            _draw_tris(flat, tris, (*colour, alpha))
        if settings.show_labels and geo.active:
            for j, name in enumerate(names.POINTS):
                if np.all(np.isfinite(geo.joints[j])):
                    x, y = px(geo.joints[j])
                    _text(x + 6 * scale, y + 4 * scale, name, (1, 1, 1, 0.85), 11)
        if geo.active and dragging:
            hover = dragging.get("point") or dragging.get("hover")
            if hover:
                j = geo.joints[names.POINT_INDEX[hover]]
                if np.all(np.isfinite(j)):
                    _draw_tris(flat, _circle(*px(j), 7.0 * scale), (1.0, 1.0, 0.2, 0.6))
            if dragging.get("point") and dragging.get("co"):
                j = geo.joints[names.POINT_INDEX[dragging["point"]]]
                target = px(dragging["co"])
                _draw_lines(lines, region, [(px(j), target)], (1.0, 1.0, 0.2, 1.0), 2.0 * scale)
                _draw_tris(flat, _circle(*target, 5.0 * scale), (1.0, 1.0, 0.2, 1.0))
                _text(target[0] + 8 * scale, target[1] + 8 * scale, dragging["point"],
                      (1.0, 1.0, 0.2, 1.0), 12)
    gpu.state.blend_set('NONE')
    y = region.height - 24 * scale
    for geo in reversed(geometry):
        text = f"{geo.actor}  frame {geo.frame}"
        if geo.frame_error == geo.frame_error:
            text += f"  reprojection {geo.frame_error:.1f} px"
        if geo.worst_error == geo.worst_error:
            text += f"  (worst: frame {geo.worst_frame}, {geo.worst_error:.1f} px)"
        _text(12 * scale, y, text, (1, 1, 1, 0.95 if geo.active else 0.6), 13)
        y -= 18 * scale


_handle = None


def register():
    """Add the draw handler to the Clip Editor (not in background mode: nothing draws there)."""
    global _handle
    if _handle is None and not bpy.app.background:
        _handle = bpy.types.SpaceClipEditor.draw_handler_add(draw_review, (), 'WINDOW', 'POST_PIXEL')


def unregister():
    """Remove the draw handler."""
    global _handle
    if _handle is not None:
        bpy.types.SpaceClipEditor.draw_handler_remove(_handle, 'WINDOW')
        _handle = None
    drag_state.clear()
    _scored.clear()
