"""THE conversion module between Blender's conventions and the interchange
format's (OpenCV) conventions. Nothing else in the add-on converts axes,
image origins, frames or lens models.

Conventions (``/work/shared/formats/README.md``):

* Blender marker ``co``: normalised, origin at the bottom-left of the frame.
  Blender pixel coordinates are ``co * (width, height)`` (still y up); this is
  the frame in which Blender (libmv) applies its lens distortion models.
* Capture pixels ``uv``: origin top-left, ``v`` down:
  ``u = x * width``, ``v = (1 - y) * height``.
* Blender camera: looks down its local -Z, +Y up, +X right.
  OpenCV camera: x right, y down, z forward; ``x_cam = R @ x_world + t``.
* Frames: capture frames are the clip's own frame numbers (first frame 1);
  scene frame = clip frame + ``clip.frame_start`` - 1.

Only numpy is used (and mathutils to set a matrix); Blender objects are read
through their attributes, and each function says which. Camera objects are
converted for the clip's image: their frame is assumed to have the clip's
aspect (the scene's render size set from the clip, as Set Scene Frames and
Setup Tracking Scene do).
"""

from collections import namedtuple

import numpy as np

from ..solvers.video_metadata import focal_px_from_equivalent

# OpenCV camera axes expressed in Blender camera axes: flip y and z.
_CV_FROM_BLENDER_CAM = np.diag([1.0, -1.0, -1.0])

DISTORTION_MODELS = ("POLYNOMIAL", "DIVISION", "NUKE", "BROWN")


# ---------------------------------------------------------------- image points

def marker_to_pixel(co, width, height):
    """Blender marker coordinates ``(..., 2)`` -> capture pixels ``uv``."""
    co = np.asarray(co, dtype=float)
    return np.stack([co[..., 0] * width, (1.0 - co[..., 1]) * height], axis=-1)


def pixel_to_marker(uv, width, height):
    """Capture pixels ``uv`` ``(..., 2)`` -> Blender marker coordinates."""
    uv = np.asarray(uv, dtype=float)
    return np.stack([uv[..., 0] / width, 1.0 - uv[..., 1] / height], axis=-1)


def clip_to_scene_frame(clip, frame):
    """Clip frame number -> scene frame (reads ``clip.frame_start``)."""
    return int(frame) + int(clip.frame_start) - 1


def scene_to_clip_frame(clip, frame):
    """Scene frame -> clip frame number (reads ``clip.frame_start``)."""
    return int(frame) - int(clip.frame_start) + 1


# ---------------------------------------------------------------- extrinsics

def matrix_world_to_extrinsics(matrix_world):
    """Blender camera ``matrix_world`` (4x4, scale ignored) -> OpenCV ``(R, t)``.

    Returns ``R`` (3, 3) and ``t`` (3,) with ``x_cam = R @ x_world + t``.
    """
    m = np.array(matrix_world, dtype=float).reshape(4, 4)
    rot = m[:3, :3] / np.linalg.norm(m[:3, :3], axis=0)  # drop object scale
    centre = m[:3, 3]
    r = _CV_FROM_BLENDER_CAM @ rot.T
    return r, -r @ centre


def extrinsics_to_matrix_world(r, t):
    """OpenCV ``(R, t)`` -> Blender camera ``matrix_world`` as a 4x4 array."""
    r = np.asarray(r, dtype=float).reshape(3, 3)
    t = np.asarray(t, dtype=float).reshape(3)
    m = np.eye(4)
    m[:3, :3] = r.T @ _CV_FROM_BLENDER_CAM
    m[:3, 3] = -r.T @ t
    return m


# ---------------------------------------------------------------- intrinsics

def _sensor_fit(cam_data, width, height):
    """Return (sensor size mm, frame size px it spans) as Blender computes them.

    Blender's AUTO fit spans the larger image side with ``sensor_width``.
    """
    fit = cam_data.sensor_fit
    if fit == "AUTO":
        return cam_data.sensor_width, (width if width >= height else height)
    if fit == "HORIZONTAL":
        return cam_data.sensor_width, width
    return cam_data.sensor_height, height


def camera_data_to_intrinsics(cam_data, width, height):
    """Blender camera data -> ``(focal_px, (cx, cy))`` for a ``width x height``
    image with square pixels (reads lens, sensor_*, shift_x, shift_y).

    The camera shift is in units of the image side the sensor spans.
    """
    if cam_data.type != "PERSP":
        raise ValueError(f"camera '{cam_data.name}' is {cam_data.type}: "
                         "only perspective cameras can be converted")
    sensor, span = _sensor_fit(cam_data, width, height)
    focal = cam_data.lens * span / sensor
    cx = 0.5 * width - cam_data.shift_x * span
    cy = 0.5 * height + cam_data.shift_y * span
    return float(focal), (float(cx), float(cy))


def intrinsics_to_camera_data(cam_data, focal_px, principal_px, width, height):
    """Write ``focal_px`` and principal point into Blender camera data
    (lens and shift), keeping its sensor fit and sensor size."""
    sensor, span = _sensor_fit(cam_data, width, height)
    cam_data.type = "PERSP"
    cam_data.lens = focal_px * sensor / span
    cam_data.shift_x = (0.5 * width - principal_px[0]) / span
    cam_data.shift_y = (principal_px[1] - 0.5 * height) / span


def blender_camera_to_opencv(cam_obj, width, height, matrix_world=None):
    """Camera object -> dict ``R`` (3, 3), ``t`` (3,), ``focal_px``,
    ``principal_px`` (2,). ``matrix_world`` overrides the object's (e.g. an
    evaluated one)."""
    focal, principal = camera_data_to_intrinsics(cam_obj.data, width, height)
    r, t = matrix_world_to_extrinsics(
        cam_obj.matrix_world if matrix_world is None else matrix_world)
    return {"R": r, "t": t, "focal_px": focal, "principal_px": np.array(principal)}


def opencv_to_blender_camera(cam_obj, r, t, focal_px, principal_px, width, height):
    """Place a camera object and set its lens so that it projects as the
    OpenCV camera ``(R, t, focal_px, principal_px)`` on a ``width x height``
    image. Returns the 4x4 ``matrix_world`` it set (as an array)."""
    import mathutils  # Blender's; imported here so numpy-only use stays possible

    m = extrinsics_to_matrix_world(r, t)
    intrinsics_to_camera_data(cam_obj.data, focal_px, principal_px, width, height)
    cam_obj.matrix_world = mathutils.Matrix(m.tolist())  # Matrix takes rows
    return m


def projection(r, t, focal_px, principal_px, points):
    """Project world points ``(N, 3)`` -> ``uv`` ``(N, 2)`` and depth ``(N,)``."""
    x = np.asarray(points, dtype=float) @ np.asarray(r).T + np.asarray(t)
    z = x[:, 2]
    uv = focal_px * x[:, :2] / z[:, None] + np.asarray(principal_px)
    return uv, z


def tracking_camera_intrinsics(tracking_camera, width, height):
    """Clip intrinsics (``clip.tracking.camera``) -> ``(focal_px, (cx, cy))``
    in capture pixels (origin top-left). Pixels must be square."""
    _check_square(tracking_camera)
    ppx, ppy = tracking_camera.principal_point_pixels
    return float(tracking_camera.focal_length_pixels), (float(ppx), float(height - ppy))


def focal_px_from_35mm_equivalent(equivalent_mm, width, height):
    """Focal length (px) of a ``width`` x ``height`` image whose lens is given as a 35 mm
    equivalent (what phones record): the same diagonal angle of view as that lens on a
    36 x 24 mm frame, the definition the equivalent uses (CIPA DC-004).  Not the width's:
    on 16:9 video that would be 4.6 % off.  The solvers' formula
    (``solvers.video_metadata``), which also takes a video's stated lens as an unknown
    focal length's first guess."""
    if not equivalent_mm > 0:
        raise ValueError(f"35 mm equivalent: expected a positive focal length in mm, got {equivalent_mm!r}")
    return focal_px_from_equivalent(equivalent_mm, width, height)


def set_tracking_camera_intrinsics(tracking_camera, focal_px, principal_px, height):
    """Write ``focal_px`` and a capture principal point into clip intrinsics."""
    tracking_camera.focal_length_pixels = focal_px
    tracking_camera.principal_point_pixels = (principal_px[0], height - principal_px[1])


def _check_square(tracking_camera):
    if abs(tracking_camera.pixel_aspect - 1.0) > 1e-6:
        raise ValueError(
            f"clip pixel aspect is {tracking_camera.pixel_aspect:g}: the capture "
            "format needs square pixels; set Track > Camera > Pixel Aspect to 1")


# ---------------------------------------------------------------- lens models

LensModel = namedtuple("LensModel", "model focal principal coefficients width height")
LensModel.__doc__ = """A clip's lens in Blender pixel coordinates (y up).

``focal`` px; ``principal`` (2,) Blender pixels; ``coefficients`` a dict named
as Blender's properties (``k1``..., ``brown_p1``...); ``width, height`` px.
"""

_COEFFICIENTS = {
    "POLYNOMIAL": ("k1", "k2", "k3"),
    "DIVISION": ("division_k1", "division_k2"),
    "NUKE": ("nuke_k1", "nuke_k2"),
    "BROWN": ("brown_k1", "brown_k2", "brown_k3", "brown_k4", "brown_p1", "brown_p2"),
}


def lens_from_tracking_camera(tracking_camera, width, height):
    """Read a clip's lens (``clip.tracking.camera``) as a :class:`LensModel`."""
    _check_square(tracking_camera)
    model = tracking_camera.distortion_model
    coeffs = {k: float(getattr(tracking_camera, k)) for k in _COEFFICIENTS[model]}
    return LensModel(model, float(tracking_camera.focal_length_pixels),
                     np.array(tracking_camera.principal_point_pixels, dtype=float),
                     coeffs, int(width), int(height))


def lens_is_ideal(lens):
    """True when the lens has no distortion (all coefficients zero)."""
    return lens is None or not any(lens.coefficients.values())


def _distort_normalized(lens, x, y):
    """libmv's Apply*DistortionModel: ideal normalised -> distorted pixels.

    Formulas of intern/libmv/libmv/simple_pipeline/distortion_models.h.
    Blender passes p1 = p2 = 0 for POLYNOMIAL, and BROWN's p1/p2 are swapped
    with respect to OpenCV's.
    """
    c, f, (px, py) = lens.coefficients, lens.focal, lens.principal
    r2 = x * x + y * y
    if lens.model == "POLYNOMIAL":
        s = 1 + r2 * (c["k1"] + r2 * (c["k2"] + r2 * c["k3"]))
        xd, yd = x * s, y * s
    elif lens.model == "DIVISION":
        s = 1 + r2 * (c["division_k1"] + r2 * c["division_k2"])
        xd, yd = x / s, y / s
    elif lens.model == "BROWN":
        k1, k2, k3, k4 = (c[f"brown_k{i}"] for i in (1, 2, 3, 4))
        p1, p2 = c["brown_p1"], c["brown_p2"]
        s = 1 + (((k4 * r2 + k3) * r2 + k2) * r2 + k1) * r2
        xd = x * s + p1 * (r2 + 2 * x * x) + p2 * 2 * x * y
        yd = y * s + p2 * (r2 + 2 * y * y) + p1 * 2 * x * y
    else:  # NUKE: the closed form maps distorted -> ideal; invert it.
        return _invert(lambda u, v: _nuke_undistort(lens, u, v), x, y,
                       start=(f * x + px, f * y + py))
    return f * xd + px, f * yd + py


def _nuke_undistort(lens, u, v):
    """libmv's InvertNukeDistortionModel: distorted pixels -> ideal normalised."""
    c, f, (px, py) = lens.coefficients, lens.focal, lens.principal
    half = 0.5 * max(lens.width, lens.height)
    xd, yd = (u - px) / half, (v - py) / half
    rd2 = xd * xd + yd * yd
    s = 1.0 / (1 + rd2 * (c["nuke_k1"] + rd2 * c["nuke_k2"]))
    return xd * s * half / f, yd * s * half / f


def _invert(fun, tx, ty, start, tol=1e-10, iterations=60):
    """Solve ``fun(a, b) = (tx, ty)`` for every point by Newton's method with a
    central-difference Jacobian (vectorised). Raises ValueError on failure."""
    a, b = (np.array(s, dtype=float, copy=True) for s in start)
    scale = max(1.0, float(np.max(np.abs(np.concatenate([np.ravel(tx), np.ravel(ty)])),
                                  initial=1.0)))
    for _ in range(iterations):
        fa, fb = fun(a, b)
        ra, rb = fa - tx, fb - ty
        if np.all(np.abs(ra) + np.abs(rb) <= tol * scale):
            return a, b
        h = 1e-6 * np.maximum(1.0, np.abs(a) + np.abs(b))
        ja = [(q - p) / (2 * h) for p, q in zip(fun(a - h, b), fun(a + h, b))]
        jb = [(q - p) / (2 * h) for p, q in zip(fun(a, b - h), fun(a, b + h))]
        det = ja[0] * jb[1] - jb[0] * ja[1]
        with np.errstate(divide="ignore", invalid="ignore"):
            da = (jb[1] * ra - jb[0] * rb) / det
            db = (ja[0] * rb - ja[1] * ra) / det
        a, b = a - da, b - db
    fa, fb = fun(a, b)
    if not np.all(np.abs(fa - tx) + np.abs(fb - ty) <= 1e3 * tol * scale):
        raise ValueError("lens distortion could not be inverted for some points: "
                         "check the clip's distortion coefficients (Track > Camera > Lens)")
    return a, b


def distort_pixels(lens, xy):
    """Ideal (undistorted) Blender pixels ``(..., 2)`` -> distorted pixels."""
    xy = np.asarray(xy, dtype=float)
    if lens_is_ideal(lens):
        return xy.copy()
    f, (px, py) = lens.focal, lens.principal
    u, v = _distort_normalized(lens, (xy[..., 0] - px) / f, (xy[..., 1] - py) / f)
    return np.stack([u, v], axis=-1)


def undistort_pixels(lens, xy):
    """Distorted Blender pixels ``(..., 2)`` -> ideal pixels (as libmv's
    ``Invert*DistortionModel``, solved numerically except for NUKE)."""
    xy = np.asarray(xy, dtype=float)
    if lens_is_ideal(lens):
        return xy.copy()
    f, (px, py) = lens.focal, lens.principal
    u, v = xy[..., 0], xy[..., 1]
    if lens.model == "NUKE":
        x, y = _nuke_undistort(lens, u, v)
    else:
        x, y = _invert(lambda a, b: _distort_normalized(lens, a, b), u, v,
                       start=((u - px) / f, (v - py) / f))
    return np.stack([f * x + px, f * y + py], axis=-1)


def markers_to_capture_uv(co, width, height, lens=None):
    """Marker ``co`` ``(N, 2)`` -> undistorted capture ``uv`` ``(N, 2)``."""
    co = np.asarray(co, dtype=float).reshape(-1, 2)
    ideal = undistort_pixels(lens, co * (width, height))
    return marker_to_pixel(ideal / (width, height), width, height)


def capture_uv_to_markers(uv, width, height, lens=None):
    """Undistorted capture ``uv`` ``(N, 2)`` -> marker ``co`` on the distorted
    footage (inverse of :func:`markers_to_capture_uv`)."""
    ideal = pixel_to_marker(np.asarray(uv, dtype=float).reshape(-1, 2), width, height)
    return distort_pixels(lens, ideal * (width, height)) / (width, height)
