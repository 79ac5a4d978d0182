"""Read the camera of every clip frame from the scene as the capture's
``camera`` dict, and write a capture's camera back into the scene.

Camera sources, by ``scene.videomocap.camera_mode``:

* ``STATIC_UNKNOWN_FOCAL``: no pose, ``focal_px`` null (the solvers assume a normal lens).
* ``STATIC_KNOWN``: the clip's intrinsics (``clip.tracking.camera``), no pose.

For both, a world up measured from the clip's horizontal scene lines
(``clip.videomocap.has_world_up``, Focal Length from Lines) becomes the
capture's ``camera.world_up`` (an extension, docs/formats.md).
* ``STATIC_POSED``: the camera object at the first frame: ``"static"`` pose.
* ``MOVING``: a camera object evaluated per frame (animated, or following the
  clip's camera solve through a Camera Solver constraint), or else the clip's
  raw reconstruction (``clip.tracking.reconstruction.cameras``).

Reading evaluates the scene at other frames; the current frame is restored.
All conversions go through :mod:`.conversions`.
"""

import os

import numpy as np

from ..solvers.formats.video import varying_frame_durations
from ..solvers.video_metadata import LensMetadata, read_display_rotation, read_lens_metadata
from . import conversions as conv


class CameraError(ValueError):
    """The scene does not provide the camera the chosen mode needs."""


def _pose(r, t):
    return {"R": np.asarray(r).tolist(), "t": np.asarray(t).tolist()}


_FILE_FACTS = {}


def _movie_fact(clip, read):
    """``read(path)`` of the clip's movie file, or None for an image sequence or a missing
    file; read once per version of the file (the panels ask at every redraw)."""
    import bpy

    if clip is None or clip.source != 'MOVIE':
        return None
    path = bpy.path.abspath(clip.filepath, library=clip.library)
    try:
        st = os.stat(path)
    except OSError:
        return None
    key = (read.__name__, path, st.st_mtime_ns, st.st_size)
    if key not in _FILE_FACTS:
        if len(_FILE_FACTS) > 64:
            _FILE_FACTS.clear()
        _FILE_FACTS[key] = read(path)
    return _FILE_FACTS[key]


def stated_lens(clip):
    """What the clip's movie file states about its lens (``solvers.video_metadata``:
    an iPhone's 35 mm equivalent); empty, its note saying why, for an image sequence or
    a missing file."""
    lens = _movie_fact(clip, read_lens_metadata)
    if lens is None:
        name = clip.name if clip is not None else "no clip"
        return LensMetadata(note=f"clip '{name}' is not a movie file that opens, so it states no lens")
    return lens


def variable_rate_warning(clip):
    """A warning (str) when the clip's movie has frames lasting far longer than others (a
    phone's variable frame rate: dropped or held frames), else None."""
    durations = _movie_fact(clip, varying_frame_durations)
    if durations is None:
        return None
    return (f"the clip's frame rate varies (frames last {1000 * durations[0]:.0f} to {1000 * durations[1]:.0f} "
            "ms, as phones record): Blender's frame numbers and the tracker's images may drift apart after a "
            "long frame; convert it to a constant rate first (e.g. ffmpeg -i IN -vf fps=30 OUT.mp4)")


# Blender shows a movie turned by the rotation its metadata records from this version on:
# 4.2.23 and 4.3.2 show the stored frames, 4.4.0, 4.5.17 and 5.0.1 turn them (measured on
# a quarter and a half turn, docs/design/tracking.md, "Session 26")
SHOWS_DISPLAY_ROTATION = (4, 4, 0)


def shown_rotation(clip):
    """The clockwise turn (degrees) from the clip's stored frames to what Blender shows, for
    a movie whose metadata records a display rotation (a phone's portrait clip); None for
    a movie without one, an image sequence or a file that does not open.

    A quarter turn is read from the clip's size (Blender turned it when its width and
    height are the stored ones swapped); a half turn, which keeps the size, from the
    Blender version."""
    import bpy

    found = _movie_fact(clip, read_display_rotation)
    if found is None or found[0] == 0:
        return None
    rotation, width, height = found
    if rotation in (90, 270) and width != height:
        return rotation if tuple(clip.size) == (height, width) else 0
    return rotation if bpy.app.version >= SHOWS_DISPLAY_ROTATION else 0


def clip_size(clip):
    """``(width, height)`` of a clip, or CameraError when it has no image."""
    width, height = clip.size
    if width <= 0 or height <= 0:
        raise CameraError(f"clip '{clip.name}' has no image data: check its file path")
    return int(width), int(height)


def solver_constraint(scene, cam_obj, clip):
    """The enabled Camera Solver constraint of ``cam_obj`` following ``clip``."""
    for con in cam_obj.constraints:
        if con.type == 'CAMERA_SOLVER' and con.enabled:
            target = scene.active_clip if con.use_active_clip else con.clip
            if target == clip:
                return con
    return None


def _is_moving(scene, cam_obj, clip):
    anim = cam_obj.animation_data
    return solver_constraint(scene, cam_obj, clip) is not None or bool(anim and anim.action)


def find_moving_camera(scene, clip, settings):
    """Choose the source of a moving camera: a camera object, or None for the
    clip's raw reconstruction. Raises CameraError when there is none."""
    if settings.camera_object is not None:
        return settings.camera_object
    candidates = [scene.camera] + [o for o in scene.objects if o.type == 'CAMERA']
    for obj in candidates:
        if obj is not None and obj.type == 'CAMERA' and _is_moving(scene, obj, clip):
            return obj
    if clip.tracking.reconstruction.is_valid:
        return None
    raise CameraError("no moving camera: solve the camera (Clip Editor > Solve) or choose "
                      "an animated camera object in VideoMocap > Camera")


def reconstruction_frames(clip):
    """Clip frames having a solved camera, sorted."""
    return sorted(c.frame for c in clip.tracking.reconstruction.cameras)


def _read_reconstruction(clip, frames):
    """Raw solved cameras -> {frame: (R, t)}; frames between solved ones are
    interpolated (translation linear, rotation slerp) as Blender does."""
    solved = {c.frame: conv.matrix_world_to_extrinsics(c.matrix)
              for c in clip.tracking.reconstruction.cameras}
    keys = sorted(solved)
    out = {}
    for f in frames:
        if f in solved:
            out[f] = solved[f]
            continue
        i = int(np.searchsorted(keys, f))
        if 0 < i < len(keys):
            out[f] = _interpolate(solved[keys[i - 1]], solved[keys[i]],
                                  (f - keys[i - 1]) / (keys[i] - keys[i - 1]))
    return out


def _interpolate(a, b, s):
    """Interpolate two (R, t) camera poses by the camera centres and a slerp."""
    from mathutils import Matrix

    qa = Matrix(a[0].tolist()).to_quaternion()
    qb = Matrix(b[0].tolist()).to_quaternion()
    r = np.array(qa.slerp(qb, s).to_matrix())
    ca, cb = -a[0].T @ a[1], -b[0].T @ b[1]
    return r, -r @ ((1 - s) * ca + s * cb)


def _check_aspect(scene, width, height, log):
    r = scene.render
    rw, rh = r.resolution_x * r.pixel_aspect_x, r.resolution_y * r.pixel_aspect_y
    if abs(rw * height - rh * width) > 1e-3 * rw * height:
        log.append(("WARNING", f"the scene's render size {r.resolution_x}x{r.resolution_y} "
                    f"has another shape than the clip ({width}x{height}): the camera "
                    "object's view is taken for the clip's frame"))


def _read_object(scene, clip, cam_obj, frames, width, height):
    """Evaluate ``cam_obj`` at each clip frame -> {frame: (R, t, focal, principal)}."""
    keep = scene.frame_current, scene.frame_subframe
    out = {}
    try:
        for f in frames:
            scene.frame_set(conv.clip_to_scene_frame(clip, f))
            ev = cam_obj.evaluated_get(_depsgraph())
            focal, principal = conv.camera_data_to_intrinsics(ev.data, width, height)
            r, t = conv.matrix_world_to_extrinsics(ev.matrix_world)
            out[f] = (r, t, focal, principal)
    finally:
        scene.frame_set(keep[0], subframe=keep[1])
    return out


def _depsgraph():
    """The evaluated depsgraph of the current context."""
    import bpy

    return bpy.context.evaluated_depsgraph_get()


def read_camera(scene, clip, settings, frame_start, frame_end):
    """Build the capture's ``camera`` dict for clip frames ``frame_start..frame_end``.

    Returns ``(camera, frames, log)``: ``frames`` the clip frames the camera
    covers (all for a static camera; for a moving one the solved range, which
    may be shorter), ``log`` a list of ``(level, message)``.
    """
    width, height = clip_size(clip)
    mode = settings.camera_mode
    log = []
    all_frames = list(range(frame_start, frame_end + 1))
    focal, principal = conv.tracking_camera_intrinsics(clip.tracking.camera, width, height)
    if mode in ("STATIC_UNKNOWN_FOCAL", "STATIC_KNOWN"):
        camera = {"focal_px": None if mode == "STATIC_UNKNOWN_FOCAL" else focal,
                  "principal_px": list(principal)}
        up = world_up(clip)
        if up is not None:
            camera["world_up"] = up
        return camera, all_frames, log
    if mode == "STATIC_POSED":
        cam_obj = settings.camera_object or scene.camera
        if cam_obj is None or cam_obj.type != 'CAMERA':
            raise CameraError("Static, Known Pose needs a camera object: set one in "
                              "VideoMocap > Camera or give the scene a camera")
        _check_aspect(scene, width, height, log)
        r, t, focal, principal = _read_object(scene, clip, cam_obj, [frame_start],
                                              width, height)[frame_start]
        return ({"focal_px": focal, "principal_px": list(principal),
                 "extrinsics": {"static": _pose(r, t)}}, all_frames, log)
    return _read_moving(scene, clip, settings, all_frames, width, height, log)


def _read_moving(scene, clip, settings, frames, width, height, log):
    cam_obj = find_moving_camera(scene, clip, settings)
    follows_solve = cam_obj is None or solver_constraint(scene, cam_obj, clip) is not None
    if follows_solve:
        solved = reconstruction_frames(clip)
        if not solved:
            raise CameraError(f"clip '{clip.name}' has no camera solve: solve the camera "
                              "(Clip Editor > Solve) first")
        frames = [f for f in frames if solved[0] <= f <= solved[-1]]
        if not frames:
            raise CameraError(f"the camera solve covers frames {solved[0]}..{solved[-1]}, "
                              "outside the clip's frame range")
    focal0, principal0 = conv.tracking_camera_intrinsics(clip.tracking.camera, width, height)
    if cam_obj is None:
        log.append(("WARNING", "using the raw camera solve, whose world is the first "
                    "camera's: set up the tracking scene (floor, scale) for a Z-up world"))
        poses = _read_reconstruction(clip, frames)
        frames = sorted(poses)
        extrinsics = {str(f): _pose(*poses[f]) for f in frames}
        return ({"focal_px": focal0, "principal_px": list(principal0),
                 "extrinsics": extrinsics}, frames, log)
    if not follows_solve:
        _check_aspect(scene, width, height, log)
    poses = _read_object(scene, clip, cam_obj, frames, width, height)
    camera = {"extrinsics": {str(f): _pose(p[0], p[1]) for f, p in poses.items()}}
    if follows_solve:  # the solve used the clip's intrinsics, whatever the lens says
        camera.update(focal_px=focal0, principal_px=list(principal0))
    else:
        focals = [p[2] for p in poses.values()]
        camera.update(focal_px=focals[0], principal_px=list(poses[frames[0]][3]))
        if max(focals) - min(focals) > 1e-6 * focals[0]:
            camera["focal_px_per_frame"] = {str(f): p[2] for f, p in poses.items()}
    return camera, frames, log


def world_up(clip):
    """The capture's ``camera.world_up`` of the clip's measured world up, or None."""
    data = clip.videomocap
    if not data.has_world_up:
        return None
    return {"direction": [float(x) for x in data.world_up],
            "sigma_deg": float(data.world_up_sigma_deg)}


def world_up_tilt_roll_deg(clip):
    """The measured world up as the camera's (tilt, roll) in degrees (positive tilt looks down)."""
    from ..solvers.keyframes.vanishing import up_tilt_roll

    return tuple(float(np.degrees(a)) for a in up_tilt_roll(clip.videomocap.world_up))


# ---------------------------------------------------------------- writing

IMPORTED_CAMERA_NAME = "VideoMocap Camera"


def camera_mode_of(camera):
    """The camera mode a capture's ``camera`` dict corresponds to."""
    extrinsics = camera.get("extrinsics")
    if not extrinsics:
        return "STATIC_UNKNOWN_FOCAL" if camera.get("focal_px") is None else "STATIC_KNOWN"
    return "STATIC_POSED" if "static" in extrinsics else "MOVING"


def write_camera(scene, clip, settings, camera):
    """Write a capture's ``camera`` dict into the scene and set the camera mode.

    Intrinsics go to the clip (``clip.tracking.camera``). A pose goes to a
    camera object named :data:`IMPORTED_CAMERA_NAME` (created when missing, its
    old animation replaced): set once when static, keyframed on every frame when
    moving; the scene's render size is then set to the clip's, so that the
    camera's view is the clip's frame. The user's own cameras are never changed.
    Returns a log of ``(level, message)``.
    """
    import bpy

    width, height = clip_size(clip)
    principal = camera.get("principal_px") or (0.5 * width, 0.5 * height)
    tcam = clip.tracking.camera
    if camera.get("focal_px") is not None:
        conv.set_tracking_camera_intrinsics(tcam, camera["focal_px"], principal, height)
    else:
        conv.set_tracking_camera_intrinsics(tcam, tcam.focal_length_pixels, principal, height)
    mode = camera_mode_of(camera)
    settings.camera_mode = mode
    up = camera.get("world_up")
    clip.videomocap.has_world_up = up is not None
    if up is not None:
        clip.videomocap.world_up = tuple(float(x) for x in up["direction"])
        clip.videomocap.world_up_sigma_deg = float(up["sigma_deg"])
    if mode in ("STATIC_UNKNOWN_FOCAL", "STATIC_KNOWN"):
        return []
    log = []
    r = scene.render
    if (r.resolution_x, r.resolution_y, r.pixel_aspect_x, r.pixel_aspect_y) != \
            (width, height, 1.0, 1.0):
        r.resolution_x, r.resolution_y = width, height
        r.pixel_aspect_x = r.pixel_aspect_y = 1.0
        log.append(("INFO", f"render size set to the clip's, {width}x{height}"))
    obj = bpy.data.objects.get(IMPORTED_CAMERA_NAME)
    if obj is None or obj.type != 'CAMERA':
        obj = bpy.data.objects.new(IMPORTED_CAMERA_NAME,
                                   bpy.data.cameras.new(IMPORTED_CAMERA_NAME))
    if obj.name not in scene.collection.objects and not obj.users_scene:
        scene.collection.objects.link(obj)
    obj.animation_data_clear()
    obj.data.animation_data_clear()
    obj.rotation_mode = 'QUATERNION'
    extrinsics = camera["extrinsics"]
    per_frame_focal = camera.get("focal_px_per_frame") or {}
    for key in sorted(extrinsics, key=lambda k: -1 if k == "static" else int(k)):
        pose = extrinsics[key]
        focal = per_frame_focal.get(key, camera.get("focal_px") or tcam.focal_length_pixels)
        conv.opencv_to_blender_camera(obj, pose["R"], pose["t"], focal, principal,
                                      width, height)
        if key != "static":
            frame = conv.clip_to_scene_frame(clip, int(key))
            obj.keyframe_insert("location", frame=frame)
            obj.keyframe_insert("rotation_quaternion", frame=frame)
            if per_frame_focal:
                obj.data.keyframe_insert("lens", frame=frame)
    settings.camera_object = obj
    return log


# ---------------------------------------------------------------- checks

# Blender's lens for a new clip (Track > Camera): a focal length nobody chose.
_DEFAULT_CLIP_FOCAL_MM = 24.0


def floor_is_set(scene, clip, cam_obj):
    """Whether the world of a camera following ``clip``'s solve has been
    oriented (Clip Editor > Solve > Orientation: Floor, Origin, Axis...).

    Those tools move the camera object (or its parent) away from the raw
    solve, whose world is the first solved camera's; an untouched camera
    object (identity transform, no parent) or no camera object at all means
    the floor was never set.
    """
    if cam_obj is None:
        return False
    if cam_obj.parent is not None:
        return True
    m = np.array(cam_obj.matrix_basis, dtype=float)
    return not np.allclose(m, np.eye(4), atol=1e-6)


def camera_warnings(scene, clip, settings, actors=None):
    """What stops or weakens a solve in the camera setup, as a list of
    ``(level, message)`` (``ERROR``: the export or solve will fail;
    ``WARNING``: it will run on guesses; ``INFO``: worth knowing).

    Checks: the camera is solved (moving), the floor is set (moving: the
    solve's orientation; static, unknown pose: ground contacts), the focal
    length is estimable (static, unknown focal: a ground contact or the
    actor's height), square pixels. ``actors``: the clip's actors by default.
    Reads only; evaluates nothing.
    """
    out = []
    try:
        clip_size(clip)
    except CameraError as err:
        return [("ERROR", str(err))]
    tcam = clip.tracking.camera
    rate = variable_rate_warning(clip)
    if rate:
        out.append(("WARNING", rate))
    if abs(tcam.pixel_aspect - 1.0) > 1e-6:
        out.append(("ERROR", f"pixel aspect is {tcam.pixel_aspect:g}: set Track > Camera > "
                    "Pixel Aspect to 1 (the capture needs square pixels)"))
    actors = list(clip.videomocap.actors) if actors is None else list(actors)
    mode = settings.camera_mode
    if mode == "MOVING":
        out += _moving_warnings(scene, clip, settings)
        return out
    if mode == "STATIC_POSED":
        cam_obj = settings.camera_object or scene.camera
        if cam_obj is None or cam_obj.type != 'CAMERA':
            out.append(("ERROR", "no camera object: set one in VideoMocap > Camera or give the "
                        "scene a camera"))
        return out
    grounded = [a for a in actors
                if any(c.kind == "ground" and not c.is_proposed for c in a.contacts)]
    if actors and not grounded:
        out.append(("WARNING", "floor not set: a static camera's floor comes from ground "
                    "contacts; add some (Contacts > Propose Ground Contacts)"))
    if mode == "STATIC_UNKNOWN_FOCAL":
        for a in actors:
            if a not in grounded and not a.height_m > 0:
                out.append(("WARNING", f"focal length not estimable for actor '{a.name}': no "
                            "ground contact and no height relate image size to distance; add "
                            "ground contacts or the actor's height, or use the clip's focal "
                            "length (Static, Known Focal)"))
    elif mode == "STATIC_KNOWN" and abs(tcam.focal_length - _DEFAULT_CLIP_FOCAL_MM) < 1e-6:
        out.append(("INFO", f"the clip's focal length is Blender's default "
                    f"({_DEFAULT_CLIP_FOCAL_MM:g} mm): check it is the real lens "
                    "(Track > Camera), or let the solver estimate it"))
    return out


def _moving_warnings(scene, clip, settings):
    try:
        cam_obj = find_moving_camera(scene, clip, settings)
    except CameraError as err:
        return [("ERROR", f"camera not solved: {err}")]
    follows = cam_obj is None or solver_constraint(scene, cam_obj, clip) is not None
    if not follows:
        return []  # an animated camera object: the user placed it in their world
    rec = clip.tracking.reconstruction
    if not rec.is_valid:
        return [("ERROR", f"camera not solved: '{cam_obj.name}' follows the camera solve of "
                 f"clip '{clip.name}', which has none: Solve > Solve Camera Motion")]
    out = []
    if rec.average_error > 1.0:
        out.append(("WARNING", f"the camera solve's error is {rec.average_error:.2f} px: "
                    "above 1 px the cameras are unreliable; clean the tracks and solve again"))
    if not floor_is_set(scene, clip, cam_obj):
        out.append(("WARNING", "floor not set: the solved world is the first camera's, not "
                    "Z up; select three bundles on the ground and use Solve > Orientation > "
                    "Floor (after Setup Tracking Scene)"))
    solved = reconstruction_frames(clip)
    if solved and (solved[0] > 1 or solved[-1] < clip.frame_duration):
        out.append(("INFO", f"the camera solve covers clip frames {solved[0]}..{solved[-1]} "
                    "only: the capture is limited to them"))
    return out
