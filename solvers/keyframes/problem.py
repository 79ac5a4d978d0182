"""The keyframe problem as arrays, built and checked from a capture's actor.

Everything the solver steps need is gathered here once: the annotated image
points at the keyframes, the direction hints as codes, the contacts that hold
at keyframes and what is known of the camera.  Bad input is rejected here with
a :class:`~solvers.formats.DocumentError` naming the field, or recorded as a
warning when the solve can go on.
"""

import os
from dataclasses import dataclass, field

import numpy as np

from .. import names
from ..formats import DocumentError
from ..skeleton import default_sole_heights
from ..video_metadata import LensMetadata, read_lens_metadata

__all__ = ["HINT_NONE", "HINT_CHILD_FARTHER", "HINT_CHILD_NEARER", "HINT_PARALLEL", "HINT_CODES",
           "MIN_POINTS", "DEFAULT_ANNOTATION_SIGMA_PX", "GroundContact", "StationaryContact", "DistanceContact",
           "KeyframeProblem", "build_problem", "LENGTH_GROUPS", "BONE_GROUP", "N_GROUPS"]

# Hint codes: the sign of dZ = depth(child) - depth(parent), or "parallel".
HINT_NONE = 0
HINT_CHILD_FARTHER = 1      # "parent_closer"
HINT_CHILD_NEARER = -1      # "child_closer"
HINT_PARALLEL = 2
HINT_CODES = {"parent_closer": HINT_CHILD_FARTHER, "child_closer": HINT_CHILD_NEARER,
              "parallel": HINT_PARALLEL}

# Points clicked by hand on a video frame (pixels, one standard deviation).
DEFAULT_ANNOTATION_SIGMA_PX = 2.0

# Fewer points than this leave a keyframe's pose to the priors.
MIN_POINTS = 5

# The bone lengths are symmetric (paper's E_s, enforced exactly): one length per
# group; a .L/.R pair shares a group.
LENGTH_GROUPS = tuple(dict.fromkeys(b[:-2] if b.endswith((".L", ".R")) else b for b in names.BONES))
BONE_GROUP = np.array([LENGTH_GROUPS.index(b[:-2] if b.endswith((".L", ".R")) else b)
                       for b in names.BONES])
N_GROUPS = len(LENGTH_GROUPS)

_P = names.POINT_INDEX


@dataclass(frozen=True)
class GroundContact:
    """A foot point on the ground at some keyframes.

    Attributes
    ----------
    point : int
        Index into ``names.POINTS`` (an ankle: heel sole, or a toe: ball sole).
    keys : ndarray of int
        Keyframe indices (into ``KeyframeProblem.frames``) where it holds.
    sole : int
        0 for the heel (ankle points), 1 for the ball of the foot (toes).
    source : int
        Index of the contact in ``actor.contacts``.
    """

    point: int
    keys: np.ndarray
    sole: int
    source: int


@dataclass(frozen=True)
class StationaryContact:
    """A point that keeps its world position over consecutive keyframes."""

    point: int
    keys: np.ndarray
    source: int


@dataclass(frozen=True)
class DistanceContact:
    """Two points at a constant (unknown) distance over some keyframes."""

    points: tuple
    keys: np.ndarray
    source: int


@dataclass
class KeyframeProblem:
    """One actor's keyframe problem.

    Attributes
    ----------
    frames : ndarray of int, shape (K,)
        The keyframes, increasing.
    uv : ndarray, shape (K, 18, 2)
        Annotated image points (pixels), NaN where not annotated.
    weight : ndarray, shape (K, 18)
        Weight of each image term (0 where not annotated).
    hints : ndarray of int8, shape (K, 17)
        ``HINT_*`` code of each bone at each keyframe.
    R, t : ndarray, shape (K, 3, 3) and (K, 3), or None
        World-to-camera pose at each keyframe; None for a static camera of
        unknown pose.
    focal : ndarray, shape (K,), or None
        Focal length (pixels) at each keyframe; None when unknown (constant).
    principal : ndarray, shape (2,)
    image_size : (int, int)
    height_m : float or None
    mass_kg : float
    ground : list of GroundContact
    stationary : list of StationaryContact
    distance : list of DistanceContact
    moving : bool
        The camera's pose differs between keyframes.
    warnings : list of str
        Problems found in the input that the solve can live with.
    annotation_sigma_px : float
        Assumed precision of the annotated points (pixels; the actor's
        ``annotation_sigma_px``, default :data:`DEFAULT_ANNOTATION_SIGMA_PX`).
    pose_prior : str
        ``"learnt"`` or ``"minimal"`` (the actor's ``pose_prior``, default ``"learnt"``).
    sole_heights : ndarray, shape (2,)
        The actor's given heel and ball sole heights (m; ``sole_heights_m``),
        NaN where not given; a lifted sole of an actor of given height is
        given here as the bare-foot default at that height plus its lift.
    sole_lift : ndarray, shape (2,)
        How far the actor's footwear lifts the heel and the ball above the
        bare foot (m; ``footwear_lift_m``), 0 where not given.  Where
        ``sole_heights`` is NaN it is added to the anthropometric estimate.
    world_up : (ndarray (3,), float) or None
        A static camera of unknown pose: the world's up in camera axes and its
        uncertainty (degrees) when measured (``camera.world_up``).
    lens : LensMetadata
        An unknown focal length: what the video file states about its lens
        (``solvers.video_metadata``); its 35 mm equivalent, when stated, is the
        focal length's first guess.  Empty when the focal length is given or
        there is no video file.
    """

    frames: np.ndarray
    uv: np.ndarray
    weight: np.ndarray
    hints: np.ndarray
    R: np.ndarray | None
    t: np.ndarray | None
    focal: np.ndarray | None
    principal: np.ndarray
    image_size: tuple
    height_m: float | None
    mass_kg: float
    ground: list = field(default_factory=list)
    stationary: list = field(default_factory=list)
    distance: list = field(default_factory=list)
    moving: bool = False
    warnings: list = field(default_factory=list)
    annotation_sigma_px: float = 2.0
    pose_prior: str = "learnt"
    sole_heights: np.ndarray = field(default_factory=lambda: np.full(2, np.nan))
    sole_lift: np.ndarray = field(default_factory=lambda: np.zeros(2))
    world_up: tuple | None = None
    lens: LensMetadata = field(default_factory=LensMetadata)

    @property
    def K(self):
        """Number of keyframes."""
        return len(self.frames)

    @property
    def observed(self):
        """Bool (K, 18): the point is annotated at the keyframe."""
        return self.weight > 0

    @property
    def known_pose(self):
        """True when the camera's pose is given."""
        return self.R is not None

    @property
    def known_focal(self):
        """True when the focal length is given."""
        return self.focal is not None

    def warn(self, text):
        """Record a warning (kept in the result's diagnostics)."""
        self.warnings.append(" ".join(str(text).split()))


def _actor_path(index):
    return f"actors[{index}]"


def _keyframe_points(actor, frames, path):
    K = len(frames)
    uv = np.full((K, len(names.POINTS), 2), np.nan)
    weight = np.zeros((K, len(names.POINTS)))
    for k, f in enumerate(frames):
        point, xy, source, w = actor.observations_at(f)
        # "key" first, then a "drag" correction for a point without one
        for s in ("drag", "key"):
            m = source == s
            uv[k, point[m]] = xy[m]
            weight[k, point[m]] = w[m] * (4.0 if s == "drag" else 1.0)
        n = int(np.sum(weight[k] > 0))
        if n < MIN_POINTS:
            have = ", ".join(names.POINTS[i] for i in np.flatnonzero(weight[k] > 0)) or "none"
            raise DocumentError(f"{path}.observations",
                                f"keyframe {f} has {n} annotated point{'s' if n != 1 else ''} ({have}); "
                                f"annotate at least {MIN_POINTS} (source \"key\") at every keyframe")
        pts = uv[k, weight[k] > 0]
        centred = pts - pts.mean(axis=0)
        s = np.linalg.svd(centred, compute_uv=False)
        if s[0] < 1e-9 or s[1] < 1e-3 * s[0] or s[1] / np.sqrt(n) < 0.5:
            raise DocumentError(f"{path}.observations",
                                f"keyframe {f}: all {n} annotated points lie on one line in the image, "
                                "which leaves the pose undetermined; check the annotation of this keyframe")
    return uv, weight


def _hints(actor, frames, path, problem_warnings):
    K = len(frames)
    hints = np.zeros((K, len(names.BONES)), np.int8)
    keyset = set(int(f) for f in frames)
    unused = sorted(f for f in actor.bone_directions if f not in keyset)
    if unused:
        problem_warnings.append(f"bone directions at frame(s) {', '.join(map(str, unused))} are not at "
                                "keyframes and are ignored")
    for k, f in enumerate(frames):
        d = actor.bone_directions_at(int(f))
        for bone, direction in d.items():
            hints[k, names.BONE_INDEX[bone]] = HINT_CODES[direction]
        # pelvis is the midpoint of the hips: the two pelvis bones point in
        # opposite directions, so their depth signs must be opposite
        a = hints[k, names.BONE_INDEX["pelvis.L"]]
        b = hints[k, names.BONE_INDEX["pelvis.R"]]
        if a != HINT_NONE and b != HINT_NONE:
            if (a == HINT_PARALLEL) != (b == HINT_PARALLEL) or (a != HINT_PARALLEL and a == b):
                inv = {v: k2 for k2, v in HINT_CODES.items()}
                raise DocumentError(f'{path}.bone_directions["{f}"]',
                                    f'pelvis.L is "{inv[int(a)]}" and pelvis.R is "{inv[int(b)]}": the pelvis '
                                    "point is the midpoint of the hips, so when one hip is nearer the camera "
                                    "the other is farther (both \"parallel\", or opposite signs); fix one of them")
    return hints


def _camera(capture, frames, path_warn):
    cam = capture.camera
    K = len(frames)
    if cam.extrinsics is None:
        R = t = None
        moving = False
    else:
        R = np.empty((K, 3, 3))
        t = np.empty((K, 3))
        for k, f in enumerate(frames):
            try:
                R[k], t[k] = cam.pose(int(f))
            except KeyError:
                raise DocumentError("camera.extrinsics", f"the camera has no pose at keyframe {f}; "
                                    "give one per frame or a \"static\" pose") from None
        moving = bool(np.ptp(R, axis=0).max() > 1e-9 or np.ptp(t, axis=0).max() > 1e-9)
    fs = [cam.focal(int(f)) for f in frames]
    if any(f is None for f in fs):
        focal = None
    else:
        focal = np.array(fs, float)
    return R, t, focal, moving


def _contacts(actor, frames, observed, path, warnings):
    ground, stationary, distance = [], [], []
    for i, c in enumerate(actor.contacts):
        keys = np.flatnonzero((frames >= c.start) & (frames <= c.end))
        if len(keys) == 0:
            continue
        label = f"contacts[{i}] ({c.kind} {' '.join(c.points)}, frames {c.start}..{c.end})"
        for p in c.points:
            missing = [int(frames[k]) for k in keys if not observed[k, _P[p]]]
            if missing:
                warnings.append(f"{label}: {p} is not annotated at keyframe(s) "
                                f"{', '.join(map(str, missing))}; its position there is inferred from the "
                                "skeleton and the contact")
        if c.kind == "ground":
            p = _P[c.point]
            ground.append(GroundContact(p, keys, 0 if c.point.startswith("ankle") else 1, i))
            if len(keys) > 1:
                stationary.append(StationaryContact(p, keys, i))
        elif c.kind == "fixed":
            if len(keys) > 1:
                stationary.append(StationaryContact(_P[c.point], keys, i))
        else:
            if len(keys) > 1:
                distance.append(DistanceContact((_P[c.points[0]], _P[c.points[1]]), keys, i))
    return ground, stationary, distance


def _soles(actor):
    """The actor's given sole heights (NaN where not given) and footwear lift (0).

    A lifted sole of an actor whose height is given is held at the bare-foot
    default at that height plus the lift, as a sole given outright: the solve's
    own length scale put the recorded runner's heel 0.7 cm lower, and through
    his grazing view that cost 6 cm (docs/design/keyframes.md, "Session 25").
    Without a height the lift rides on the solve's scale (``energy.sole_centre``).
    """
    keys = ("ankle", "toe")
    heights = np.array([(actor.sole_heights_m or {}).get(k, np.nan) for k in keys], float)
    lift = np.array([(actor.footwear_lift_m or {}).get(k, 0.0) for k in keys], float)
    if actor.height_m is not None:
        bare = default_sole_heights(float(actor.height_m))
        for i, k in enumerate(keys):
            if lift[i] > 0 and not np.isfinite(heights[i]):
                heights[i] = bare[k] + lift[i]
    return heights, lift


def build_problem(capture, actor_index=0):
    """Return the :class:`KeyframeProblem` of one actor of a capture.

    Parameters
    ----------
    capture : solvers.formats.Capture
    actor_index : int

    Raises
    ------
    DocumentError
        A keyframe has fewer than ``MIN_POINTS`` annotated points, or all its
        points on one line; the pelvis hints contradict each other; the camera
        has no pose at a keyframe.
    """
    actor = capture.actors[actor_index]
    path = _actor_path(actor_index)
    frames = np.asarray(sorted(int(f) for f in actor.keyframes), np.int64)
    warnings = []
    uv, weight = _keyframe_points(actor, frames, path)
    hints = _hints(actor, frames, path, warnings)
    R, t, focal, moving = _camera(capture, frames, warnings)
    ground, stationary, distance = _contacts(actor, frames, weight > 0, path, warnings)
    cam = capture.camera
    sole_heights, sole_lift = _soles(actor)
    return KeyframeProblem(
        frames=frames, uv=uv, weight=weight, hints=hints, R=R, t=t, focal=focal,
        principal=np.asarray(cam.principal_px, float),
        image_size=(int(capture.video.width), int(capture.video.height)),
        height_m=None if actor.height_m is None else float(actor.height_m),
        mass_kg=float(actor.mass_kg), ground=ground, stationary=stationary, distance=distance,
        moving=moving, warnings=warnings,
        annotation_sigma_px=(DEFAULT_ANNOTATION_SIGMA_PX if actor.annotation_sigma_px is None
                             else float(actor.annotation_sigma_px)),
        pose_prior=actor.pose_prior or "learnt",
        sole_heights=sole_heights, sole_lift=sole_lift,
        world_up=cam.world_up, lens=_lens(capture, focal))


def _lens(capture, focal):
    """What the video file says about its lens, when the focal length is unknown."""
    path = capture.video_file()
    if focal is not None:
        return LensMetadata()
    if not path or not os.path.isfile(path):
        return LensMetadata(note="the capture names no video file to read a lens from")
    return read_lens_metadata(path)
