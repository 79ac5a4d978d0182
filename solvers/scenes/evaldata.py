"""Recorded motions as :class:`~.motions.Motion`: BVH files (CMU) and DeepMimic clips.

Both loaders map the data's joints to the 18 points of ``solvers.names``,
convert Y-up data to the Z-up world (a proper rotation, so a right-handed
recording stays right-handed; a left-handed one is mirrored and says so in
``meta``), put the floor at ``z = 0`` under the lowest sole of the clip and
detect the ground contacts from the soles' height and speed.  The data's own
geometry is kept (``Motion.q`` is None; :meth:`Motion.rigidified` gives an
exactly representable version).

Nothing here is needed by the tests: the data lives outside the repository
(``shared/evaldata``) and tests that use it skip when it is absent.
"""

import json
import os

import numpy as np
from scipy.spatial.transform import Rotation

from .. import names
from ..skeleton import default_sole_heights, standing_height
from .motions import Motion, contact_intervals, measured_lengths, symmetric_lengths

__all__ = ["load_bvh", "bvh_points", "parse_bvh_text", "load_deepmimic", "detect_ground_contacts", "y_up_to_z_up", "resample_points",
           "CMU_UNIT_M", "BvhError"]

CMU_UNIT_M = 0.056444          # CMU mocap length unit in metres
_P = names.POINT_INDEX
# a joint faster than this between two frames is a discontinuity, not motion (m/s)
_TELEPORT_MPS = 12.0
# Y-up (x left or forward, y up, z forward or right) -> Z-up: (X, Y, Z) -> (X, -Z, Y), det +1
_Y_TO_Z = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])


class BvhError(ValueError):
    """A BVH file cannot be read or lacks a joint the mapping needs."""


def y_up_to_z_up(points):
    """Rotate Y-up coordinates (..., 3) into the Z-up world (a proper rotation)."""
    return np.asarray(points, float) @ _Y_TO_Z.T


def resample_points(points, fps_in, fps_out):
    """Linearly resample a trajectory (F, ..., 3) from ``fps_in`` to ``fps_out``.

    The first frame is kept; the clip ends at the last output frame not after
    the input's end.

    Returns
    -------
    ndarray, shape (F', ..., 3)
    """
    P = np.asarray(points, float)
    F = P.shape[0]
    duration = (F - 1) / fps_in
    n = int(np.floor(duration * fps_out + 1e-9)) + 1
    x = np.arange(n) * (fps_in / fps_out)
    j = np.minimum(np.floor(x).astype(int), F - 2)
    u = (x - j).reshape((-1,) + (1,) * (P.ndim - 1))
    return (1 - u) * P[j] + u * P[j + 1]


# ---------------------------------------------------------------------------
# ground: floor level, sole heights, contacts

def _foot_points(points):
    return {p: points[:, _P[p]] for p in names.FOOT_CONTACT_POINTS}


def _flat_foot(ankle_z, toe_z):
    """Frames (bool (F,)) where a foot is flat: its heel and ball both within 2 cm of their
    lowest (2nd percentile) heights."""
    return ((ankle_z < np.percentile(ankle_z, 2) + 0.02) & (toe_z < np.percentile(toe_z, 2) + 0.02))


def _estimate_sole_heights(points, height_guess_m):
    """Heel and ball-of-foot heights from flat-foot frames of the clip (Z up, unlevelled).

    The ball sole height is the anthropometric default; the heel sole height
    adds the ankle's height above the toe point in frames where both are
    at their lowest (the foot flat on the floor).
    """
    toe_h = default_sole_heights(height_guess_m)["toe"]
    diffs = []
    for side in ("L", "R"):
        a = points[:, _P[f"ankle.{side}"], 2]
        t = points[:, _P[f"toe.{side}"], 2]
        flat = _flat_foot(a, t)
        if flat.sum() >= 3:
            diffs.append(np.median(a[flat] - t[flat]))
    if not diffs:
        return default_sole_heights(height_guess_m)
    return {"ankle": float(toe_h + max(np.mean(diffs), 0.0)), "toe": float(toe_h)}


FLOORS = ("lowest", "flat")


def _flat_floor(points, sole, fps):
    """The level the feet stand on flat (m), or None: per foot, the median sole height of
    its heel and of its ball over the frames where both are within 2 cm of their lowest
    (2nd percentile) and the heel moves slower than 0.2 m/s; the mean over the feet that
    have two such frames."""
    gaps = []
    for side in ("L", "R"):
        a = points[:, _P[f"ankle.{side}"]]
        t = points[:, _P[f"toe.{side}"], 2]
        speed = np.linalg.norm(np.gradient(a, axis=0), axis=1) * fps
        flat = _flat_foot(a[:, 2], t) & (speed < 0.2)
        if flat.sum() >= 2:
            gaps += [np.median(a[flat, 2]) - sole["ankle"], np.median(t[flat]) - sole["toe"]]
    return float(np.mean(gaps)) if gaps else None


def _level_floor(points, sole, fps, tips=None, floor="lowest"):
    """Shift points so the soles' floor is at z = 0; return (points, shift).

    ``"lowest"``: the lowest sole level the feet rest on: per foot point, the
    1st percentile of its sole height over the frames where it moves slower
    than 0.2 m/s (single-frame glitches do not count), lowest of the points.
    ``"flat"``: the level the feet stand on flat (:func:`_flat_floor`; the
    lowest without flat-foot frames).  A recording's stance is noisy and dips,
    so the lowest level lies under it: the DeepMimic walk's stance 0.5 cm above
    it, the run's 2.5 cm, CMU 01_01's 1.2 cm.
    """
    if floor not in FLOORS:
        raise ValueError(f"floor: {floor!r} is not one of {', '.join(FLOORS)}")
    shift = _flat_floor(points, sole, fps) if floor == "flat" else None
    if shift is None:
        levels = []
        for p in names.FOOT_CONTACT_POINTS:
            x = points[:, _P[p]]
            h = sole["ankle" if p.startswith("ankle") else "toe"]
            speed = np.linalg.norm(np.gradient(x, axis=0), axis=1) * fps
            slow = speed < 0.2
            z = x[slow if slow.sum() >= 10 else slice(None), 2] - h
            levels.append(np.percentile(z, 1.0))
        shift = float(min(levels))
    out = points.copy()
    out[..., 2] -= shift
    if tips is not None:
        tips = {k: v - np.array([0.0, 0.0, shift]) for k, v in tips.items()}
    return out, shift, tips


# detect_ground_contacts(above_stance=True): the frames a foot point's stance
# level is measured over are those within this height of the floor (and slow),
# the default contact tolerance
STANCE_WINDOW_M = 0.05


def detect_ground_contacts(points, fps, sole_heights, toe_tips=None, height_tol_m=0.05,
                           speed_tol_mps=0.5, forefoot_speed_tol_mps=1.0, min_duration_s=0.05,
                           above_stance=False):
    """Ground contacts of the foot points from sole height and speed.

    A foot point is in contact when its sole is within ``height_tol_m`` of
    the floor (``z = 0``) and it moves slower than ``speed_tol_mps``.  With
    ``above_stance``, ``height_tol_m`` is measured from the point's own stance
    level instead: the median height of its sole over the frames where it is
    within :data:`STANCE_WINDOW_M` of the floor and that slow (the floor if
    fewer than two).  A recording's feet need not stand exactly on the floor
    its loader fits (the DeepMimic walk's balls stand 0.5 cm above it, the
    run's 3 cm), so a tolerance tighter than the default 5 cm needs it.  With
    ``toe_tips``, the forefoot (``toe.*``) also counts as in contact while the
    toe tip is that low and slower than ``forefoot_speed_tol_mps``: in a
    push-off the ball of the foot rises while the toes still press the floor,
    and the flight only starts when they leave.  Gaps and contacts shorter
    than ``min_duration_s`` are removed.

    Parameters
    ----------
    points : ndarray, shape (F, 18, 3)
        World points (m), floor at z = 0.
    fps : float
    sole_heights : dict
        ``{"ankle": m, "toe": m}``; the toe tip's sole is taken ``toe`` below it.
    toe_tips : dict, optional
        ``{"toe.L": (F, 3), "toe.R": (F, 3)}`` toe-tip positions (m).
    above_stance : bool
        Measure ``height_tol_m`` above each point's stance level, not above
        the floor.

    Returns
    -------
    dict of str to ndarray of bool, shape (F,)
    """
    out = {}
    n_min = max(1, int(round(min_duration_s * fps)))

    def test(x, h, vmax):
        speed = np.linalg.norm(np.gradient(x, axis=0), axis=1) * fps
        gap = x[:, 2] - h
        level = 0.0
        if above_stance:
            stance = (gap < STANCE_WINDOW_M) & (speed < vmax)
            level = float(np.median(gap[stance])) if stance.sum() >= 2 else 0.0
        return (gap - level < height_tol_m) & (speed < vmax)

    for p, x in _foot_points(points).items():
        h = sole_heights["ankle" if p.startswith("ankle") else "toe"]
        m = test(x, h, speed_tol_mps)
        if toe_tips is not None and p in toe_tips:
            m |= test(np.asarray(toe_tips[p], float), h, forefoot_speed_tol_mps)
        m = _remove_short(~_remove_short(~m, n_min), n_min)
        out[p] = m
    return out


def detect_hand_contacts(points, fps, height_tol_m=0.10, speed_tol_mps=1.0, min_duration_s=0.05):
    """Hands resting on the floor (a cartwheel, a handstand), from the wrists' height and speed.

    A wrist is in contact while it is within ``height_tol_m`` of the floor (``z = 0``;
    a palm flat on the floor puts the wrist joint 4-6 cm up in DeepMimic's cartwheel)
    and moves slower than ``speed_tol_mps`` (the wrist rolls over the planted palm at
    0.6-0.9 m/s there, as the ball over the toes: 0.5 m/s split each contact in two);
    runs shorter than ``min_duration_s`` are dropped.  The capture marks them as
    ``"fixed"`` contacts: the spec's ground contacts are the feet's.

    Parameters
    ----------
    points : ndarray, shape (F, 18, 3)
        World points (m), floor at z = 0.
    fps : float

    Returns
    -------
    dict of str to ndarray of bool, shape (F,)
        ``"wrist.L"``, ``"wrist.R"``.
    """
    points = np.asarray(points, float)
    if points.ndim != 3 or points.shape[1:] != (len(names.POINTS), 3):
        raise ValueError(f"points: expected shape (F, {len(names.POINTS)}, 3), got {points.shape}")
    n_min = max(1, int(round(min_duration_s * fps)))
    out = {}
    for p in ("wrist.L", "wrist.R"):
        x = points[:, _P[p]]
        speed = np.linalg.norm(np.gradient(x, axis=0), axis=1) * fps
        out[p] = _remove_short((x[:, 2] < height_tol_m) & (speed < speed_tol_mps), n_min)
    return out


def _remove_short(mask, n_min):
    """Clear runs of True shorter than n_min frames."""
    m = mask.copy()
    for a, b in contact_intervals(m, 0):
        if b - a + 1 < n_min:
            m[a:b + 1] = False
    return m


def _handedness_fix(points):
    """Mirror x when the data's left side is on the actor's right (a left-handed source)."""
    left = points[:, _P["hip.L"]] - points[:, _P["hip.R"]]
    forward = np.cross(left, [0.0, 0.0, 1.0])
    toes = (points[:, _P["toe.L"]] - points[:, _P["ankle.L"]]
            + points[:, _P["toe.R"]] - points[:, _P["ankle.R"]])
    if np.mean(np.einsum("fi,fi->f", forward[:, :2], toes[:, :2])) >= 0:
        return points, False
    return points * np.array([-1.0, 1.0, 1.0]), True


def _finish(name, fps, points, sole, mass_kg, meta, fps_out, detect, tips=None, floor="lowest"):
    points, mirrored = _handedness_fix(points)
    if mirrored and tips is not None:
        tips = {k: v * np.array([-1.0, 1.0, 1.0]) for k, v in tips.items()}
    if fps_out is not None and abs(fps_out - fps) > 1e-9:
        points = resample_points(points, fps, fps_out)
        if tips is not None:
            tips = {k: resample_points(v, fps, fps_out) for k, v in tips.items()}
        fps = float(fps_out)
    points, shift, tips = _level_floor(points, sole, fps, tips, floor)
    contacts = detect_ground_contacts(points, fps, sole, tips, **(detect or {}))
    lengths = measured_lengths(points).mean(axis=0)
    sym = symmetric_lengths(lengths)
    height = standing_height(sym, sole["ankle"])
    meta = dict(meta, floor_shift_m=shift, mirrored=mirrored)
    return Motion(name, float(fps), points, None, lengths, sole, contacts, float(mass_kg), float(height), 1, meta)


# ---------------------------------------------------------------------------
# BVH

def _parse_bvh(path):
    with open(path, "r", encoding="utf-8", errors="replace") as f:
        return parse_bvh_text(f.read(), path)


def parse_bvh_text(text, path="BVH"):
    """Hierarchy, frame time (s) and channel values (F, channels) of a BVH text.

    ``path`` is only named in the error messages.  Raises :class:`BvhError`.
    """
    head, sep, motion = text.partition("MOTION")
    if not sep:
        raise BvhError(f"{path}: no MOTION section; is this a BVH file?")
    tokens = head.split()
    joints = []      # dicts: name, parent, offset, channels
    stack = []
    i = 0
    pending = None
    while i < len(tokens):
        tok = tokens[i]
        if tok in ("ROOT", "JOINT"):
            pending = {"name": tokens[i + 1], "parent": stack[-1] if stack else -1,
                       "offset": np.zeros(3), "channels": []}
            i += 2
        elif tok == "End":
            parent = stack[-1]
            pending = {"name": joints[parent]["name"] + "_end", "parent": parent,
                       "offset": np.zeros(3), "channels": []}
            i += 2
        elif tok == "{":
            joints.append(pending)
            stack.append(len(joints) - 1)
            i += 1
        elif tok == "}":
            stack.pop()
            i += 1
        elif tok == "OFFSET":
            joints[stack[-1]]["offset"] = np.array([float(v) for v in tokens[i + 1:i + 4]])
            i += 4
        elif tok == "CHANNELS":
            n = int(tokens[i + 1])
            joints[stack[-1]]["channels"] = tokens[i + 2:i + 2 + n]
            i += 2 + n
        else:
            i += 1
    lines = motion.strip().splitlines()
    try:
        n_frames = int(lines[0].split(":")[1])
        frame_time = float(lines[1].split(":")[1])
        data = np.array([[float(v) for v in ln.split()] for ln in lines[2:2 + n_frames]])
    except (IndexError, ValueError):
        raise BvhError(f"{path}: cannot read the MOTION section (Frames:, Frame Time:, values)") from None
    n_ch = sum(len(j["channels"]) for j in joints)
    if data.ndim != 2 or data.shape != (n_frames, n_ch):
        raise BvhError(f"{path}: expected {n_frames} frames of {n_ch} values, got {data.shape}")
    return joints, frame_time, data


def _bvh_fk(joints, data):
    """World positions (F, J, 3) and rotations (F, J, 3, 3) of every BVH joint."""
    F = len(data)
    pos = np.zeros((F, len(joints), 3))
    rot = np.zeros((F, len(joints), 3, 3))
    col = 0
    for j, jt in enumerate(joints):
        ch = jt["channels"]
        vals = data[:, col:col + len(ch)]
        col += len(ch)
        trans = np.tile(jt["offset"], (F, 1))
        axes, angles = "", []
        for k, c in enumerate(ch):
            if c.endswith("position"):
                trans[:, "XYZ".index(c[0])] += vals[:, k]
            elif c.endswith("rotation"):
                axes += c[0].upper()
                angles.append(vals[:, k])
        R_local = (Rotation.from_euler(axes, np.stack(angles, -1), degrees=True).as_matrix()
                   if axes else np.tile(np.eye(3), (F, 1, 1)))
        p = jt["parent"]
        if p < 0:
            pos[:, j] = trans
            rot[:, j] = R_local
        else:
            pos[:, j] = pos[:, p] + np.einsum("fij,fj->fi", rot[:, p], trans)
            rot[:, j] = rot[:, p] @ R_local
    return pos, rot


# our point -> BVH joint (CMU / Motionbuilder naming); "pelvis", "thorax",
# "neck" and "head" are derived (see load_bvh)
_BVH_JOINTS = {
    "hip.L": "LeftUpLeg", "knee.L": "LeftLeg", "ankle.L": "LeftFoot", "toe.L": "LeftToeBase",
    "hip.R": "RightUpLeg", "knee.R": "RightLeg", "ankle.R": "RightFoot", "toe.R": "RightToeBase",
    "shoulder.L": "LeftArm", "elbow.L": "LeftForeArm", "wrist.L": "LeftHand",
    "shoulder.R": "RightArm", "elbow.R": "RightForeArm", "wrist.R": "RightHand",
    "neck": "Head", "head": "Head_end",
}


def bvh_points(joints, data, scale=CMU_UNIT_M, source="BVH"):
    """The 18 points (Z up, metres) of BVH frames with CMU joint naming.

    The mapping of :func:`load_bvh`, for frames that need not be one motion
    (the pose prior's tool samples single frames of many clips).

    Parameters
    ----------
    joints : list of dict
        The hierarchy, as parsed from the file's header.
    data : ndarray, shape (F, channels)
        Channel values of F frames.
    scale : float
        Metres per file length unit.
    source : str
        Named in the error message.

    Returns
    -------
    points : ndarray, shape (F, 18, 3)
    tips : dict
        ``toe.L`` / ``toe.R`` end-site positions (F, 3) where the file has them.

    Raises
    ------
    BvhError
        A joint of the mapping is missing.
    """
    index = {j["name"]: i for i, j in enumerate(joints)}
    need = list(_BVH_JOINTS.values()) + ["Spine1", "LeftShoulder", "RightShoulder"]
    missing = [n for n in need if n not in index]
    if missing:
        raise BvhError(f"{source}: missing joints {', '.join(missing)} (CMU naming expected)")
    pos, rot = _bvh_fk(joints, np.atleast_2d(np.asarray(data, float)))
    F = len(pos)
    P = np.zeros((F, len(names.POINTS), 3))
    for p, j in _BVH_JOINTS.items():
        P[:, _P[p]] = pos[:, index[j]]
    P[:, _P["pelvis"]] = 0.5 * (P[:, _P["hip.L"]] + P[:, _P["hip.R"]])
    # shoulder rest positions in the Spine1 frame (the clavicle joints sit on Spine1)
    mid = 0.5 * sum(joints[index[s]]["offset"] + joints[index[a]]["offset"]
                    for s, a in (("LeftShoulder", "LeftArm"), ("RightShoulder", "RightArm")))
    sp = index["Spine1"]
    P[:, _P["thorax"]] = pos[:, sp] + np.einsum("fij,j->fi", rot[:, sp], mid)
    P = y_up_to_z_up(P) * float(scale)
    tips = {f"toe.{x}": y_up_to_z_up(pos[:, index[f"{n}ToeBase_end"]]) * float(scale)
            for x, n in (("L", "Left"), ("R", "Right")) if f"{n}ToeBase_end" in index}
    return P, tips


def load_bvh(path, fps=None, scale=CMU_UNIT_M, mass_kg=70.0, name=None, contact_options=None,
             floor="lowest"):
    """Load a BVH recording (CMU skeleton naming) as a Motion.

    Mapping: ``pelvis`` is the midpoint of the two hip joints (``LeftUpLeg``,
    ``RightUpLeg``); ``thorax`` is the point of the upper spine (``Spine1``)
    at the rest position of the middle of the two shoulder joints (the base of
    the neck between the shoulders); ``neck`` is the ``Head`` joint (base of
    the skull) and ``head`` the end site above it (top of the head); ``toe``
    is ``*ToeBase`` (the ball of the foot); shoulders, elbows and wrists are
    ``*Arm``, ``*ForeArm``, ``*Hand``.

    Parameters
    ----------
    path : str
        BVH file, Y up.
    fps : float or None
        Resample (linearly) to this rate; None keeps the file's rate.
    scale : float
        Metres per file length unit (CMU: 0.056444).
    mass_kg : float
        Body mass to store (the file has none).
    name : str or None
        Motion name; default the file name without extension.
    contact_options : dict, optional
        Thresholds for :func:`detect_ground_contacts`.
    floor : {"lowest", "flat"}
        Where ``z = 0`` goes (:func:`_level_floor`): under the lowest slow sole,
        or where the feet stand flat.

    Returns
    -------
    Motion
        ``q`` None, lengths measured (mean over frames), the floor at
        ``z = 0``, contacts detected, ``meta`` with the source and floor shift.

    Raises
    ------
    BvhError
        Unreadable file or a joint of the mapping is missing.
    """
    joints, frame_time, data = _parse_bvh(path)
    P, tips = bvh_points(joints, data, scale, source=path)
    fps_file = 1.0 / frame_time
    # CMU conversions often start with a rest pose the actor "teleports" from
    dropped = 0
    while len(P) - dropped > 3:
        jump = np.linalg.norm(P[dropped + 1] - P[dropped], axis=-1).max() * fps_file
        nxt = np.linalg.norm(P[dropped + 2] - P[dropped + 1], axis=-1).max() * fps_file
        if jump > _TELEPORT_MPS and nxt < _TELEPORT_MPS / 2:
            dropped += 1
        else:
            break
    P = P[dropped:]
    tips = {k: v[dropped:] for k, v in tips.items()} or None
    sole = _estimate_sole_heights(P, 1.75)
    meta = {"source": os.path.abspath(path), "format": "bvh", "fps_file": fps_file, "scale_m": scale,
            "dropped_leading_frames": dropped}
    name = name or os.path.splitext(os.path.basename(path))[0]
    return _finish(name, fps_file, P, sole, mass_kg, meta, fps, contact_options, tips, floor)


# ---------------------------------------------------------------------------
# DeepMimic

_DM_POINTS = {
    "pelvis": "root", "hip.L": "left_hip", "knee.L": "left_knee", "ankle.L": "left_ankle",
    "hip.R": "right_hip", "knee.R": "right_knee", "ankle.R": "right_ankle",
    "shoulder.L": "left_shoulder", "elbow.L": "left_elbow", "wrist.L": "left_wrist",
    "shoulder.R": "right_shoulder", "elbow.R": "right_elbow", "wrist.R": "right_wrist",
    "thorax": "neck",
}
_DM_PARAMS = {"none": 7, "spherical": 4, "revolute": 1, "fixed": 0}
# base of the skull above the neck joint (m, in the neck frame)
_DM_SKULL_BASE_M = 0.09
# ball of the foot along the foot box, from the heel (fraction of its length)
_DM_BALL_FRACTION = 0.72


def _quat_wxyz(q):
    q = np.asarray(q, float)
    return Rotation.from_quat(np.concatenate([q[..., 1:], q[..., :1]], -1)).as_matrix()


def load_deepmimic(path, character_path=None, fps=None, name=None, contact_options=None, floor="lowest"):
    """Load a DeepMimic motion clip (``humanoid3d_*.txt``) as a Motion.

    Each frame is ``[dt, root position (3), root rotation (w, x, y, z), then
    per joint of the character in ID order: 4 (spherical, quaternion wxyz),
    1 (revolute, angle about z) or 0 (fixed) values]`` - for the humanoid:
    chest, neck, right hip, knee, ankle, shoulder, elbow, left hip, knee,
    ankle, shoulder, elbow.  A joint's world pose is its parent's times the
    attachment offset times its rotation (DeepMimic's ``cKinTree``).  The
    character is Y up, facing +x, with its right side at +z.

    Mapping: ``pelvis`` is the root, ``thorax`` the neck joint (base of the
    neck, between the shoulders), ``neck`` the base of the skull 9 cm up the
    neck segment, ``head`` the top of the head sphere, ``toe`` the ball of the
    foot inside the foot box (72 % of its length from the heel, 2 cm above
    its sole); the heel sole height is the ankle's height above the box's
    bottom.

    Parameters
    ----------
    path : str
        Motion file (JSON with ``"Frames"``).
    character_path : str or None
        Character file; default ``humanoid3d_character.txt`` next to ``path``.
    fps : float or None
        Resample to this rate; None keeps the clip's rate (``1 / dt``).
    name : str or None
        Motion name; default ``deepmimic_<clip>``.
    contact_options : dict, optional
        Thresholds for :func:`detect_ground_contacts`.
    floor : {"lowest", "flat"}
        Where ``z = 0`` goes (:func:`_level_floor`): under the lowest slow sole,
        or where the feet stand flat.

    Returns
    -------
    Motion
        Mass from the character's body definitions.
    """
    if character_path is None:
        character_path = os.path.join(os.path.dirname(os.path.abspath(path)), "humanoid3d_character.txt")
    with open(path, "r", encoding="utf-8") as f:
        clip = json.load(f)
    with open(character_path, "r", encoding="utf-8") as f:
        char = json.load(f)
    joints = char["Skeleton"]["Joints"]
    joints = sorted(joints, key=lambda j: j["ID"])
    frames = np.asarray(clip["Frames"], float)
    n_params = 1 + sum(_DM_PARAMS[j["Type"]] for j in joints)
    if frames.ndim != 2 or frames.shape[1] != n_params:
        raise ValueError(f"{path}: frames have {frames.shape[1:]} values, the character "
                         f"{os.path.basename(character_path)} needs {n_params}")
    F = len(frames)
    pos = {}
    rot = {}
    col = 1
    for j in joints:
        n = _DM_PARAMS[j["Type"]]
        vals = frames[:, col:col + n]
        col += n
        if any(abs(j.get(k, 0.0)) > 1e-12 for k in ("AttachThetaX", "AttachThetaY", "AttachThetaZ")):
            raise ValueError(f"{character_path}: joint {j['Name']} has an attachment rotation (not supported)")
        if j["Parent"] < 0:
            pos[j["ID"]] = vals[:, 0:3]
            rot[j["ID"]] = _quat_wxyz(vals[:, 3:7])
            continue
        if j["Type"] == "spherical":
            R = _quat_wxyz(vals)
        elif j["Type"] == "revolute":
            R = Rotation.from_rotvec(vals[:, :1] * np.array([0.0, 0.0, 1.0])).as_matrix()
        else:
            R = np.tile(np.eye(3), (F, 1, 1))
        p = j["Parent"]
        attach = np.array([j["AttachX"], j["AttachY"], j["AttachZ"]])
        pos[j["ID"]] = pos[p] + np.einsum("fij,j->fi", rot[p], attach)
        rot[j["ID"]] = rot[p] @ R
    by_name = {j["Name"]: j["ID"] for j in joints}
    bodies = {b["Name"]: b for b in char.get("BodyDefs", [])}
    P = np.zeros((F, len(names.POINTS), 3))
    for p, jn in _DM_POINTS.items():
        P[:, _P[p]] = pos[by_name[jn]]
    neck = by_name["neck"]
    head_body = bodies.get("neck", {"AttachY": 0.175, "Param0": 0.205})
    head_top = head_body["AttachY"] + 0.5 * head_body["Param0"]
    P[:, _P["neck"]] = pos[neck] + rot[neck][:, :, 1] * _DM_SKULL_BASE_M
    P[:, _P["head"]] = pos[neck] + rot[neck][:, :, 1] * head_top
    foot = bodies.get("right_ankle", {"AttachX": 0.045, "AttachY": -0.0225, "Param0": 0.177, "Param1": 0.055})
    bottom = foot["AttachY"] - 0.5 * foot["Param1"]
    toe_h = 0.02
    ball = np.array([foot["AttachX"] - 0.5 * foot["Param0"] + _DM_BALL_FRACTION * foot["Param0"],
                     bottom + toe_h, 0.0])
    tip = np.array([foot["AttachX"] + 0.5 * foot["Param0"] - 0.01, bottom + toe_h, 0.0])
    tips = {}
    for side, jn in (("L", "left_ankle"), ("R", "right_ankle")):
        a = by_name[jn]
        P[:, _P[f"toe.{side}"]] = pos[a] + np.einsum("fij,j->fi", rot[a], ball)
        tips[f"toe.{side}"] = y_up_to_z_up(pos[a] + np.einsum("fij,j->fi", rot[a], tip))
    P = y_up_to_z_up(P)
    dt = float(frames[0, 0]) if frames[0, 0] > 0 else float(np.median(frames[frames[:, 0] > 0, 0]))
    sole = {"ankle": float(-bottom), "toe": toe_h}
    mass = sum(float(b.get("Mass", 0.0)) for b in bodies.values()) or 70.0
    clip_name = os.path.splitext(os.path.basename(path))[0].replace("humanoid3d_", "")
    meta = {"source": os.path.abspath(path), "format": "deepmimic", "fps_file": 1.0 / dt,
            "character": os.path.abspath(character_path)}
    return _finish(name or f"deepmimic_{clip_name}", 1.0 / dt, P, sole, mass, meta, fps, contact_options, tips,
                   floor)
