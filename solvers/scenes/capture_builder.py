"""Capture documents (``videomocap.capture/1``) of a motion seen by a camera.

:func:`make_capture` plays the user: it annotates the 18 points at keyframes
(with pixel noise and a few omissions), states which end of each bone is
nearer the camera, marks the ground contacts and lists the points to track.
It returns the document (plain JSON types) and the :class:`GroundTruth` the
solvers' results are compared with.
"""

from dataclasses import dataclass

import numpy as np

from .. import names
from .cameras import CameraTrack
from .motions import Motion, contact_intervals
from .projection import project, to_camera
from .render import point_visibility

__all__ = ["make_capture", "GroundTruth", "CAPTURE_FORMAT", "EXTRINSICS_MODES",
           "default_keyframe_count", "keyframe_frames", "bone_direction_labels"]

CAPTURE_FORMAT = "videomocap.capture/1"
EXTRINSICS_MODES = ("known", "static", "none")
_P = names.POINT_INDEX


@dataclass(eq=False)
class GroundTruth:
    """What the capture was made from, for scoring the solvers.

    Attributes
    ----------
    frames : ndarray of int, shape (F,)
        Frame numbers (the capture's numbering).
    points : ndarray, shape (F, 18, 3)
        World joint positions (m).
    uv : ndarray, shape (F, 18, 2)
        Noise-free projections (pixels).
    depth : ndarray, shape (F, 18)
        Camera depth of each point (m).
    in_image : ndarray of bool, shape (F, 18)
        In front of the camera and inside the image.
    visible : ndarray of bool, shape (F, 18)
        ``in_image`` and not hidden by another part of the rendered body.
    q : ndarray, shape (F, 37), or None
        Skeleton coordinates (procedural motions).
    camera : CameraTrack
    lengths : ndarray, shape (17,)
        Bone lengths (m).
    sole_heights : dict
        ``{"ankle": m, "toe": m}``.
    ground_contacts : dict of str to ndarray of bool, shape (F,)
    keyframes : list of int
    fps, mass_kg, height_m : float
    motion_name : str
    """

    frames: np.ndarray
    points: np.ndarray
    uv: np.ndarray
    depth: np.ndarray
    in_image: np.ndarray
    visible: np.ndarray
    q: object
    camera: CameraTrack
    lengths: np.ndarray
    sole_heights: dict
    ground_contacts: dict
    keyframes: list
    fps: float
    mass_kg: float
    height_m: float
    motion_name: str

    def index(self, frame):
        """0-based index of frame number ``frame``."""
        i = int(frame) - int(self.frames[0])
        if not 0 <= i < len(self.frames):
            raise KeyError(f"frame {frame} is outside {self.frames[0]}..{self.frames[-1]}")
        return i


def default_keyframe_count(motion, spacing_s=0.5):
    """About one keyframe every ``spacing_s`` seconds, first and last included (>= 2)."""
    return max(2, int(round(motion.duration / spacing_s)) + 1)


def keyframes_every(motion, step):
    """Every ``step``-th frame of ``motion`` from its first, and its last (list of int).

    The tracker needs a frame between keyframes: where the last gap would be one frame the
    last keyframe moves to the last frame instead (the last segment one frame longer).
    """
    step = int(step)
    if step < 2:
        raise ValueError(f"step: keyframes must be at least 2 frames apart, got {step}")
    frames = list(range(motion.frame_start, motion.frame_end + 1, step))
    if motion.frame_end - frames[-1] >= 2:
        frames.append(motion.frame_end)
    else:
        frames[-1] = motion.frame_end
    return frames


def keyframe_frames(motion, keyframes=None):
    """Keyframe numbers from a count, an explicit list, or the default.

    Parameters
    ----------
    motion : Motion
    keyframes : None, int or sequence of int
        None: :func:`default_keyframe_count`; an int: that many evenly spaced
        frames from the first to the last; a sequence: those frame numbers.

    Returns
    -------
    list of int
        Sorted, unique, at least two.
    """
    first, last = motion.frame_start, motion.frame_end
    if keyframes is None:
        keyframes = default_keyframe_count(motion)
    if isinstance(keyframes, (int, np.integer)) and not isinstance(keyframes, bool):
        n = int(keyframes)
        if not 2 <= n <= motion.n_frames:
            raise ValueError(f"keyframes: a count must be between 2 and {motion.n_frames} (the motion's "
                             f"frames), got {n}")
        return sorted({int(v) for v in np.round(np.linspace(first, last, n))})
    try:
        frames = [int(k) for k in keyframes]
    except (TypeError, ValueError):
        raise ValueError(f"keyframes: expected None, a count or a list of frame numbers, got {keyframes!r}") from None
    if any(float(k) != int(k) for k in keyframes):
        raise ValueError("keyframes: frame numbers must be integers")
    bad = [k for k in frames if not first <= k <= last]
    if bad:
        raise ValueError(f"keyframes: frame {bad[0]} is outside the motion's frames {first}..{last}")
    if len(set(frames)) != len(frames):
        raise ValueError("keyframes: a frame is listed twice")
    if len(frames) < 2:
        raise ValueError("keyframes: at least two are needed (the first and last frame to reconstruct)")
    return sorted(frames)


def bone_direction_labels(depth, threshold_m=0.02):
    """Bone direction labels from point depths.

    Parameters
    ----------
    depth : ndarray, shape (..., 18)
        Camera depth of each point (m).
    threshold_m : float
        Depth difference below which a bone counts as parallel to the image.

    Returns
    -------
    ndarray of str, shape (..., 17)
        ``"parent_closer"`` (the bone's from-point is nearer the camera),
        ``"child_closer"`` or ``"parallel"``, in ``names.BONES`` order.
    """
    a = [_P[f] for f, _ in names.BONE_ENDS.values()]
    b = [_P[t] for _, t in names.BONE_ENDS.values()]
    dz = depth[..., b] - depth[..., a]
    out = np.where(dz > 0, "parent_closer", "child_closer").astype("<U13")
    out[np.abs(dz) < threshold_m] = "parallel"
    return out


def _check_fraction(value, name, hi=1.0):
    if not (np.isfinite(value) and 0.0 <= value <= hi):
        raise ValueError(f"{name}: expected a fraction between 0 and {hi}, got {value!r}")
    return float(value)


def _pose(R, t):
    return {"R": [[float(x) for x in row] for row in R], "t": [float(x) for x in t]}


def _camera_doc(camera, frames, known_focal, extrinsics):
    if extrinsics not in EXTRINSICS_MODES:
        raise ValueError(f"extrinsics: expected one of {', '.join(EXTRINSICS_MODES)}, got {extrinsics!r}")
    doc = {"focal_px": None, "principal_px": [float(camera.principal_px[0]), float(camera.principal_px[1])]}
    if known_focal:
        doc["focal_px"] = float(camera.focal_px[0])
        if camera.is_zooming:
            doc["focal_px_per_frame"] = {str(int(f)): float(v) for f, v in zip(frames, camera.focal_px)}
    elif camera.is_zooming:
        raise ValueError("known_focal: an unknown focal length must be constant but this camera zooms; "
                         "use known_focal=True or a camera without zoom")
    if extrinsics == "known":
        doc["extrinsics"] = {str(int(f)): _pose(camera.R[i], camera.t[i]) for i, f in enumerate(frames)}
    elif not camera.is_static:
        raise ValueError(f"extrinsics: {extrinsics!r} describes a static camera but this one moves; "
                         "use extrinsics='known'")
    elif extrinsics == "static":
        doc["extrinsics"] = {"static": _pose(camera.R[0], camera.t[0])}
    else:
        doc["extrinsics"] = None
    return doc


def _track_point_list(track_points):
    if track_points is None:
        return list(names.POINTS)
    out = []
    for p in track_points:
        if p not in _P:
            raise ValueError(f"track_points: unknown point {p!r}; use names from solvers.names.POINTS")
        if p in out:
            raise ValueError(f"track_points: {p!r} is listed twice")
        out.append(p)
    return out


def make_capture(motion, camera, keyframes=None, noise_px=0.0, occlusion=0.0, track_points=None,
                 known_focal=True, extrinsics="known", seed=0, video_path=None,
                 bone_direction_fraction=1.0, parallel_threshold_m=0.02, drop_hidden=False,
                 track_noise_px=None, known_height=True, actor_name="athlete", declare_noise=False,
                 known_soles=False):
    """Annotate a motion seen by a camera as a user would, and keep the ground truth.

    Parameters
    ----------
    motion : Motion
    camera : CameraTrack
        One pose per frame of the motion.
    keyframes : None, int or sequence of int
        See :func:`keyframe_frames`; the capture reconstructs from the first
        to the last keyframe.
    noise_px : float
        Standard deviation of the Gaussian noise added to each annotated
        coordinate (pixels); the noisy position is clipped into the image.
    occlusion : float
        Fraction (0-0.5) of keyframe annotations left out at random (a point
        absent at a frame is unobserved).
    track_points : None or sequence of str
        Points for the 2D tracker; None: all 18.
    known_focal : bool
        Write the focal length (per frame for a zooming camera); False writes
        ``null`` (unknown, constant: the solvers estimate it).
    extrinsics : {"known", "static", "none"}
        ``"known"``: the pose at every frame; ``"static"``: one pose for all
        frames (static cameras only); ``"none"``: unknown static pose (static
        cameras only).
    seed : int
        Seed of the noise, omissions and bone-direction subset.
    video_path : str or None
        ``video.path`` to write (relative to the capture file); None omits it.
    bone_direction_fraction : float
        Fraction (0-1) of the 17 bones given a direction at each keyframe.
    parallel_threshold_m : float
        A bone whose ends differ in depth by less than this is ``"parallel"``.
    drop_hidden : bool
        Also leave out keyframe annotations of points the body hides.
    track_noise_px : float or None
        When a number: add ``"track"`` observations of every visible point at
        every non-key frame of the range, with this pixel noise, as a perfect
        tracker would (for testing the solvers without the tracker).
    known_height : bool
        Write the motion's height (``height_m``); False writes ``null``.
    actor_name : str
    declare_noise : bool
        Write ``noise_px`` as the actor's ``annotation_sigma_px`` (how precise
        the annotations are); False leaves the solvers' default (2 px).
    known_soles : bool
        Write the motion's sole heights as the actor's ``sole_heights_m`` (a
        user who knows the footwear); False leaves them to the solvers.

    Returns
    -------
    capture : dict
        The ``videomocap.capture/1`` document (plain JSON types).
    ground_truth : GroundTruth
    """
    if not isinstance(motion, Motion):
        raise TypeError("motion: expected a solvers.scenes.Motion")
    if not isinstance(camera, CameraTrack):
        raise TypeError("camera: expected a solvers.scenes.CameraTrack")
    if camera.n_frames != motion.n_frames:
        raise ValueError(f"camera: {camera.n_frames} frames but the motion has {motion.n_frames}")
    if not (np.isfinite(noise_px) and noise_px >= 0):
        raise ValueError(f"noise_px: expected a non-negative pixel noise, got {noise_px!r}")
    occlusion = _check_fraction(occlusion, "occlusion", 0.5)
    bone_direction_fraction = _check_fraction(bone_direction_fraction, "bone_direction_fraction")
    if track_noise_px is not None and not (np.isfinite(track_noise_px) and track_noise_px >= 0):
        raise ValueError(f"track_noise_px: expected None or a non-negative pixel noise, got {track_noise_px!r}")
    rng = np.random.default_rng(seed)
    frames = motion.frames
    kf = keyframe_frames(motion, keyframes)
    first, last = kf[0], kf[-1]
    W, H = camera.width, camera.height

    uv = project(motion.points, camera)
    depth = to_camera(motion.points, camera)[..., 2]
    in_image = (np.isfinite(uv).all(-1) & (depth > 0) & (uv[..., 0] >= 0) & (uv[..., 0] <= W)
                & (uv[..., 1] >= 0) & (uv[..., 1] <= H))
    visible = point_visibility(motion.points, camera, motion.height_m, motion.sole_heights) & in_image

    observations = []

    def observe(frame_indices, sigma, source, drop, hidden_too):
        for i in frame_indices:
            noise = rng.normal(0.0, sigma, size=(len(names.POINTS), 2)) if sigma > 0 else np.zeros((18, 2))
            omit = rng.random(len(names.POINTS)) < drop
            for j, p in enumerate(names.POINTS):
                if not in_image[i, j] or omit[j] or (hidden_too and not visible[i, j]):
                    continue
                x = np.clip(uv[i, j] + noise[j], [0.0, 0.0], [W, H])
                observations.append({"point": p, "frame": int(frames[i]),
                                     "uv": [float(x[0]), float(x[1])], "source": source})

    kf_idx = [int(k - motion.frame_start) for k in kf]
    observe(kf_idx, noise_px, "key", occlusion, drop_hidden)
    if track_noise_px is not None:
        others = [i for i in range(first - motion.frame_start, last - motion.frame_start + 1)
                  if i not in set(kf_idx)]
        observe(others, track_noise_px, "track", occlusion, True)
        observations.sort(key=lambda o: (o["frame"], _P[o["point"]]))

    labels = bone_direction_labels(depth[kf_idx], parallel_threshold_m)
    n_dir = int(round(bone_direction_fraction * len(names.BONES)))
    directions = {}
    for row, k in zip(labels, kf):
        chosen = np.sort(rng.choice(len(names.BONES), size=n_dir, replace=False)) if n_dir else []
        if len(chosen):
            directions[str(int(k))] = {names.BONES[b]: str(row[b]) for b in chosen}

    contacts = []
    for p in names.FOOT_CONTACT_POINTS:
        for a, b in contact_intervals(motion.ground_contacts[p], motion.frame_start):
            a, b = max(a, first), min(b, last)
            if a <= b:
                contacts.append({"kind": "ground", "point": p, "start": int(a), "end": int(b)})
    contacts.sort(key=lambda c: (c["start"], names.FOOT_CONTACT_POINTS.index(c["point"])))

    video = {"path": None if video_path is None else str(video_path).replace("\\", "/"),
             "width": int(W), "height": int(H), "fps": float(motion.fps),
             "frame_start": int(motion.frame_start), "frame_end": int(motion.frame_end)}
    if video_path is None:
        del video["path"]
    actor = {"name": str(actor_name), "mass_kg": float(motion.mass_kg),
             "height_m": float(motion.height_m) if known_height else None,
             "keyframes": [int(k) for k in kf], "observations": observations,
             "bone_directions": directions, "contacts": contacts,
             "track_points": _track_point_list(track_points)}
    if declare_noise:
        actor["annotation_sigma_px"] = float(noise_px)
    if known_soles:
        actor["sole_heights_m"] = {k: float(v) for k, v in motion.sole_heights.items()}
    capture = {"format": CAPTURE_FORMAT, "video": video,
               "camera": _camera_doc(camera, frames, bool(known_focal), extrinsics),
               "actors": [actor]}
    truth = GroundTruth(frames=frames.copy(), points=motion.points.copy(), uv=uv, depth=depth,
                        in_image=in_image, visible=visible,
                        q=None if motion.q is None else motion.q.copy(), camera=camera,
                        lengths=motion.lengths.copy(), sole_heights=dict(motion.sole_heights),
                        ground_contacts={k: v.copy() for k, v in motion.ground_contacts.items()},
                        keyframes=list(kf), fps=float(motion.fps), mass_kg=float(motion.mass_kg),
                        height_m=float(motion.height_m), motion_name=motion.name)
    return capture, truth
