"""The pinhole camera of captures and results, and its JSON form.

Convention (``shared/formats``): ``x_cam = R @ x_world + t`` with OpenCV axes
(x right, y down, z forward); ``u = f * x / z + cx``, ``v = f * y / z + cy``;
pixels with the origin at the image's top-left corner.
"""

from dataclasses import dataclass, field as dc_field

import numpy as np

from ._equality import ValueEquality
from ._fields import (extra_fields, field, frame_ranges, get_frame_key, get_number,
                      get_object, get_vector, key, require, show)
from .errors import DocumentError
from .jsonio import to_jsonable

__all__ = ["Camera", "STATIC", "parse_camera", "camera_to_dict", "ROTATION_TOLERANCE"]

STATIC = "static"
ROTATION_TOLERANCE = 1e-4
_KNOWN = ("focal_px", "principal_px", "extrinsics", "focal_px_per_frame", "world_up")
MAX_WORLD_UP_SIGMA_DEG = 45.0


@dataclass(eq=False)
class Camera(ValueEquality):
    """Intrinsics and (optionally) the pose of the camera.

    Attributes
    ----------
    focal_px : float or None
        Focal length in pixels; None: unknown and constant (the solvers estimate it).
    principal_px : ndarray, shape (2,)
        Principal point ``(cx, cy)`` in pixels.
    extrinsics : None or dict
        None: static camera of unknown pose.  ``{"static": (R, t)}``: one pose
        for all frames.  ``{frame: (R, t)}``: a moving camera, one pose per
        frame.  ``R`` is (3, 3), ``t`` is (3,) in metres.
    focal_px_per_frame : dict of int to float, or None
        Per-frame focal length of a zooming camera.
    world_up : (ndarray (3,), float) or None
        A static camera of unknown pose: the world's up direction measured in
        camera axes (unit vector) and its uncertainty (degrees, one standard
        deviation), e.g. from horizontal scene lines (an extension,
        ``docs/formats.md``); None: not measured.
    extra : dict
        Fields of the document this version does not know, written back unchanged.
    """

    focal_px: float | None
    principal_px: np.ndarray
    extrinsics: dict | None = None
    focal_px_per_frame: dict | None = None
    world_up: tuple | None = None
    extra: dict = dc_field(default_factory=dict)

    def __post_init__(self):
        self.principal_px = np.asarray(self.principal_px, dtype=float)
        if self.extrinsics is not None:
            self.extrinsics = {k: (np.asarray(R, dtype=float), np.asarray(t, dtype=float))
                               for k, (R, t) in self.extrinsics.items()}

    @property
    def is_static_unknown(self):
        """True when the camera is static and its pose is unknown."""
        return self.extrinsics is None

    @property
    def is_static(self):
        """True when one pose (known or not) holds for every frame."""
        return self.extrinsics is None or STATIC in self.extrinsics

    @property
    def is_moving(self):
        """True when the pose is given per frame."""
        return not self.is_static

    def pose(self, frame):
        """Return ``(R, t)`` at ``frame``, or None when the pose is unknown.

        Raises
        ------
        KeyError
            A moving camera has no pose at ``frame``.
        """
        if self.extrinsics is None:
            return None
        if STATIC in self.extrinsics:
            return self.extrinsics[STATIC]
        try:
            return self.extrinsics[int(frame)]
        except KeyError:
            raise KeyError(f"the camera has no pose at frame {frame}") from None

    def focal(self, frame):
        """Return the focal length in pixels at ``frame`` (None when unknown)."""
        if self.focal_px_per_frame is not None and int(frame) in self.focal_px_per_frame:
            return self.focal_px_per_frame[int(frame)]
        return self.focal_px

    def intrinsic_matrix(self, frame=None):
        """Return the 3x3 matrix K at ``frame``.

        Raises
        ------
        ValueError
            The focal length is unknown.
        """
        f = self.focal_px if frame is None else self.focal(frame)
        if f is None:
            raise ValueError("the focal length is unknown")
        cx, cy = self.principal_px
        return np.array([[f, 0.0, cx], [0.0, f, cy], [0.0, 0.0, 1.0]])


def _parse_rotation(value, path):
    if (not isinstance(value, list) or len(value) != 3
            or not all(isinstance(row, list) and len(row) == 3 for row in value)):
        raise DocumentError(path, f"expected a 3x3 rotation matrix (3 rows of 3 numbers), got {show(value)}")
    R = np.stack([get_vector(row, 3, f"{path}[{i}]") for i, row in enumerate(value)])
    err = float(np.abs(R @ R.T - np.eye(3)).max())
    if err > ROTATION_TOLERANCE:
        raise DocumentError(path, f"not a rotation matrix: R R^T differs from the identity by {err:.2g} "
                                  f"(tolerance {ROTATION_TOLERANCE:g}); write an orthonormal R")
    if np.linalg.det(R) < 0:
        raise DocumentError(path, "determinant is -1 (a reflection); a camera rotation has determinant +1 "
                                  "(check the axes: x right, y down, z forward)")
    return R


def _parse_pose(value, path):
    obj = get_object(value, path, 'an object {"R": 3x3, "t": [x, y, z]}')
    R = _parse_rotation(require(obj, "R", path, "3x3 world-to-camera rotation"), field(path, "R"))
    t = get_vector(require(obj, "t", path, "world-to-camera translation, metres"), 3, field(path, "t"))
    return R, t


def _check_frame(frame, path, frame_range):
    if frame_range is not None and not frame_range[0] <= frame <= frame_range[1]:
        raise DocumentError(path, f"frame {frame} is outside the video range {frame_range[0]}..{frame_range[1]}")


def _missing(required, present):
    missing = sorted(set(required) - set(present))
    text = frame_ranges(missing)
    return text if len(text) <= 80 else text[:77] + "..."


def parse_camera(value, path="camera", *, image_size=None, frame_range=None,
                 required_frames=None, require_pose=False):
    """Return the :class:`Camera` of a ``camera`` object.

    Parameters
    ----------
    value : dict
        The JSON object.
    path : str
        Its JSON path.
    image_size : (int, int), optional
        ``(width, height)``; the principal point defaults to the image centre.
        Without it ``principal_px`` is required.
    frame_range : (int, int), optional
        Inclusive frame range that per-frame keys must lie in.
    required_frames : iterable of int, optional
        Frames a moving camera must have a pose (and a zoom focal) for.
    require_pose : bool
        Reject a camera of unknown pose and unknown focal (results).
    """
    obj = get_object(value, path)
    focal = obj.get("focal_px")
    focal = None if focal is None else get_number(focal, field(path, "focal_px"), positive=True)

    if "principal_px" in obj and obj["principal_px"] is not None:
        principal = get_vector(obj["principal_px"], 2, field(path, "principal_px"))
    elif image_size is not None:
        principal = np.array([image_size[0] / 2.0, image_size[1] / 2.0])
    else:
        raise DocumentError(field(path, "principal_px"), "missing required field ([cx, cy] in pixels)")

    required = None if required_frames is None else sorted(set(int(f) for f in required_frames))
    per_frame = None
    if obj.get("focal_px_per_frame") is not None:
        fpath = field(path, "focal_px_per_frame")
        per_frame = {}
        for k, v in get_object(obj["focal_px_per_frame"], fpath).items():
            frame = get_frame_key(k, fpath)
            _check_frame(frame, key(fpath, k), frame_range)
            per_frame[frame] = get_number(v, key(fpath, k), positive=True)
        per_frame = dict(sorted(per_frame.items()))
        if required is not None and not set(required) <= set(per_frame):
            raise DocumentError(fpath, f"a zooming camera needs a focal length at every frame; "
                                       f"missing {_missing(required, per_frame)}")
    if require_pose and focal is None and per_frame is None:
        raise DocumentError(field(path, "focal_px"), "missing required field (the focal length the solvers used)")

    extrinsics = None
    epath = field(path, "extrinsics")
    if obj.get("extrinsics") is not None:
        ext = get_object(obj["extrinsics"], epath, 'an object {"static": pose} or {"<frame>": pose, ...}')
        if STATIC in ext:
            if len(ext) != 1:
                raise DocumentError(epath, 'a "static" pose holds for every frame; remove the per-frame keys '
                                           'or the "static" key')
            extrinsics = {STATIC: _parse_pose(ext[STATIC], key(epath, STATIC))}
        else:
            if not ext:
                raise DocumentError(epath, 'empty; use null for an unknown static pose or "static" for a known one')
            extrinsics = {}
            for k, v in ext.items():
                frame = get_frame_key(k, epath)
                _check_frame(frame, key(epath, k), frame_range)
                extrinsics[frame] = _parse_pose(v, key(epath, k))
            extrinsics = dict(sorted(extrinsics.items()))
            if required is not None and not set(required) <= set(extrinsics):
                raise DocumentError(epath, f"a moving camera needs a pose at every frame "
                                           f"{required[0]}..{required[-1]}; missing {_missing(required, extrinsics)} "
                                           f'(use "static" for one pose at all frames)')
    elif require_pose:
        raise DocumentError(epath, 'missing required field (the pose the solvers used: "static" or per frame)')

    world_up = None
    if obj.get("world_up") is not None:
        world_up = _parse_world_up(obj["world_up"], field(path, "world_up"), extrinsics)
    return Camera(focal, principal, extrinsics, per_frame, world_up, extra_fields(obj, _KNOWN))


def _parse_world_up(value, path, extrinsics):
    obj = get_object(value, path, 'an object {"direction": [x, y, z], "sigma_deg": degrees}')
    if extrinsics is not None:
        raise DocumentError(path, "only for a static camera of unknown pose: the extrinsics already "
                                  "give the camera's orientation; remove world_up or the extrinsics")
    d = get_vector(require(obj, "direction", path, "the world's up direction in camera axes"), 3,
                   field(path, "direction"))
    n = float(np.linalg.norm(d))
    if not n > 1e-9:
        raise DocumentError(field(path, "direction"), "a zero vector has no direction; write the "
                                                      "world's up in camera axes (x right, y down, z forward)")
    sigma = get_number(require(obj, "sigma_deg", path, "its uncertainty in degrees"), field(path, "sigma_deg"),
                       positive=True)
    if sigma > MAX_WORLD_UP_SIGMA_DEG:
        raise DocumentError(field(path, "sigma_deg"), f"{sigma:g} degrees says nothing about the camera's "
                                                      f"orientation (at most {MAX_WORLD_UP_SIGMA_DEG:g}); "
                                                      "leave world_up out instead")
    return d / n, float(sigma)


def camera_to_dict(camera):
    """Return the JSON object of ``camera`` (plain lists and numbers)."""
    out = {}
    out["focal_px"] = None if camera.focal_px is None else float(camera.focal_px)
    out["principal_px"] = [float(x) for x in camera.principal_px]
    if camera.extrinsics is None:
        out["extrinsics"] = None
    else:
        out["extrinsics"] = {str(k): {"R": np.asarray(R, float).tolist(), "t": np.asarray(t, float).tolist()}
                             for k, (R, t) in camera.extrinsics.items()}
    if camera.focal_px_per_frame is not None:
        out["focal_px_per_frame"] = {str(k): float(v) for k, v in camera.focal_px_per_frame.items()}
    if camera.world_up is not None:
        out["world_up"] = {"direction": [float(x) for x in camera.world_up[0]],
                           "sigma_deg": float(camera.world_up[1])}
    for k, v in to_jsonable(camera.extra).items():
        out.setdefault(k, v)
    return out
