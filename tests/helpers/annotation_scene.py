"""Shared by tests/blender/test_annotation.py and test_keypoint_import.py: the
generated clip (``solvers.scenes`` jump, rendered once per session), a Clip
Editor context for background mode, undo helpers and a snapshot of every
annotation a clip holds. Needs the bpy module and the ``videomocap`` package
that tests/blender/conftest.py sets up.
"""

import os

import bpy
import numpy as np

from videomocap.solvers import names

WIDTH, HEIGHT = 320, 180
_cache = {}


def generated_scene(folder):
    """The jump seen by a static camera (unknown focal), rendered into
    ``folder`` once per process: a ``solvers.scenes.scene.Scene``."""
    if "scene" not in _cache:
        from videomocap.solvers.scenes.scene import make_scene

        os.makedirs(folder, exist_ok=True)
        _cache["scene"] = make_scene("jump", "static_unknown", out_dir=str(folder),
                                     width=WIDTH, height=HEIGHT, motion_blur=False, seed=3)
    return _cache["scene"]


def load_clip(scene):
    """Load the scene's video as a movie clip, active in the Blender scene."""
    clip = bpy.data.movieclips.load(scene.video_path)
    assert tuple(clip.size) == (WIDTH, HEIGHT), tuple(clip.size)
    assert clip.frame_duration == scene.motion.n_frames
    bpy.context.scene.active_clip = clip
    return clip


def clip_editor(clip):
    """A Clip Editor area showing ``clip`` (background mode has no editor of
    its own): the ``temp_override`` arguments clip operators need."""
    window = bpy.context.window_manager.windows[0]
    area = window.screen.areas[0]
    area.type = 'CLIP_EDITOR'
    space = area.spaces.active
    space.clip = clip
    space.view = 'CLIP'
    region = next(r for r in area.regions if r.type == 'WINDOW')
    return dict(window=window, area=area, region=region, space_data=space)


def start_undo():
    """Create the undo stack (background mode starts without one) and push a
    first step; operators then record steps when called with undo=True
    (``bpy.ops.x('EXEC_DEFAULT', True, ...)``)."""
    bpy.ops.ed.undo_push(message="test start")


def gt_marker(scene, frame, point):
    """Ground-truth marker coordinates of ``point`` at clip ``frame``."""
    uv = scene.ground_truth.uv[frame - scene.motion.frame_start, names.POINT_INDEX[point]]
    return float(uv[0] / WIDTH), float(1.0 - uv[1] / HEIGHT)


def snapshot(clip):
    """Every annotation of ``clip`` and the scene's VideoMocap settings as
    plain data (floats rounded), for equality checks across undo and reload."""
    data = clip.videomocap
    actors = []
    for a in data.actors:
        actors.append({
            "name": a.name, "mass": round(a.mass_kg, 4), "height": round(a.height_m, 4),
            "soles": (round(a.heel_height_m, 4), round(a.ball_height_m, 4),
                      round(a.heel_lift_m, 4), round(a.ball_lift_m, 4)),
            "active": (a.active_keyframe_index, a.active_contact_index),
            "color": tuple(round(c, 4) for c in a.color),
            "track_points": sorted(a.track_points),
            "keyframes": [(k.frame, sorted((h.bone, h.direction) for h in k.bone_directions))
                          for k in a.keyframes],
            "contacts": [(c.kind, c.point, c.point_b if c.kind == "distance" else None,
                          c.start, c.end, c.is_proposed) for c in a.contacts],
        })
    objects = {}
    for o in clip.tracking.objects:
        objects[o.name] = {t.name: [(m.frame, round(m.co[0], 5), round(m.co[1], 5), m.mute,
                                     m.is_keyed) for m in t.markers] for t in o.tracks}
    s = bpy.context.scene.videomocap
    settings = (s.camera_mode, s.show_overlay, s.overlay_labels, s.overlay_all_actors,
                s.overlay_legend)
    return {"actors": actors, "active_actor": data.active_actor_index, "objects": objects,
            "settings": settings}


def marker_co(clip, actor, point, frame):
    """``(x, y, mute, keyed)`` of a marker exactly at ``frame``, or None."""
    obj = clip.tracking.objects.get(actor)
    track = obj.tracks.get(point) if obj is not None else None
    m = track.markers.find_frame(frame, exact=True) if track is not None else None
    return None if m is None else (m.co[0], m.co[1], m.mute, m.is_keyed)


def annotate_keyframe(clip, scene, frame, points=names.POINTS, occluded=()):
    """Place ``points`` of the active actor at their true positions at
    ``frame`` through ``videomocap.place_point``; ``occluded`` ones marked so."""
    bpy.context.scene.frame_set(frame)
    for p in points:
        if p in occluded:
            assert bpy.ops.videomocap.place_point(point=p, occluded=True) == {'FINISHED'}
        else:
            assert bpy.ops.videomocap.place_point(
                point=p, location=gt_marker(scene, frame, p)) == {'FINISHED'}


def true_uv(scene, frame):
    """Ground-truth pixels ``(18, 2)`` at ``frame``."""
    return np.asarray(scene.ground_truth.uv[frame - scene.motion.frame_start])
