"""Synthetic and recorded test scenes: motions, cameras, captures, videos.

The demo, the tests and the benchmarks take their inputs from here::

    from solvers.scenes import make_scene
    scene = make_scene("jump", "static_unknown", noise_px=1.0, out_dir="out/jump")
    # out/jump/capture.json (videomocap.capture/1) and out/jump/video.mp4
    scene.ground_truth.points      # (F, 18, 3) world metres, what to recover

Building blocks, usable one by one:

- motions: :class:`Motion`, :func:`procedural_jump`, :func:`procedural_walk`
  (exactly representable by the skeleton model, exact contacts);
  :func:`load_bvh`, :func:`load_deepmimic` (recorded data, ``shared/evaldata``).
- cameras: :class:`CameraTrack`, :func:`static_camera`,
  :func:`pan_tilt_zoom_camera`, :func:`moving_camera`, :func:`orbit_camera`,
  :func:`look_at`.
- :func:`project` (world points to pixels, the formats' pinhole convention).
- :func:`make_capture` (capture document + :class:`GroundTruth`).
- :func:`render_video` (textured capsule body, OpenCV imported on use).
- :func:`make_scene` (all of it, writing ``capture.json`` and ``video.mp4``).
- :func:`wall_edges` (scene edges to measure a focal length from).

Conventions: world metres, Z up, ground ``z = 0``; camera ``x_cam = R x + t``
with OpenCV axes; pixels from the image's top-left corner; frames numbered
from ``Motion.frame_start`` (1).  Nothing here imports ``bpy``.
"""

from .motions import GRAVITY, Motion, contact_intervals, procedural_jump, procedural_walk
from .evaldata import detect_ground_contacts, detect_hand_contacts, load_bvh, load_deepmimic
from .cameras import (CameraTrack, check_in_view, facing_direction, look_at, moving_camera,
                      orbit_camera, pan_tilt_zoom_camera, static_camera)
from .projection import camera_depths, project, to_camera
from .capture_builder import (GroundTruth, bone_direction_labels, keyframe_frames, keyframes_every,
                              make_capture)
from .render import VideoWriteError, body_capsules, point_visibility, render_background, render_frame, render_video
from .scene import CAMERA_PRESETS, Scene, make_scene
from .lines import wall_edges

__all__ = [
    "GRAVITY", "Motion", "contact_intervals", "procedural_jump", "procedural_walk",
    "detect_ground_contacts", "detect_hand_contacts", "load_bvh", "load_deepmimic",
    "CameraTrack", "check_in_view", "facing_direction", "look_at", "moving_camera", "orbit_camera",
    "pan_tilt_zoom_camera", "static_camera",
    "camera_depths", "project", "to_camera",
    "GroundTruth", "bone_direction_labels", "keyframe_frames", "keyframes_every", "make_capture",
    "VideoWriteError", "body_capsules", "point_visibility", "render_background", "render_frame",
    "render_video",
    "CAMERA_PRESETS", "Scene", "make_scene", "wall_edges",
]
