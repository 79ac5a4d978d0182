"""Analytic inverse kinematics: joint angles from 18 world points.

The points fix every bone direction; three rotations they leave free are fixed
by convention, documented in ``docs/design/skeleton.md``:

* the root's x axis runs from ``hip.R`` to ``hip.L`` and its z axis is the
  component of the back orthogonal to it (so ``back.flex`` takes no part of the
  trunk's lean: the pelvis carries it);
* ``back.twist`` turns the thorax to face the shoulder line;
* ball joints followed by a hinge (neck, humerus, femur) twist so that the hinge
  child lies in its plane on the flexion side, except within 20 degrees of
  straight (and for the head's nod, which bends both ways), where the twist
  nearer a reference wins: for the thigh, the twist the foot points along;
  otherwise zero (a slightly hyperextended knee is not
  a knee twisted by 180 degrees); with a straight hinge the twist is zero.

Lengths in the points are not used: a bone's length comes from the model.
"""

import numpy as np

from .. import names
from . import rotations as rot
from .definition import DOF_LOWER, DOF_UPPER, JOINTS, JOINT_DOF_START, N_DOFS

_P = names.POINT_INDEX
_HINGE_CHILD = {"neck": "head", "humerus.L": "radius.L", "humerus.R": "radius.R",
                "femur.L": "tibia.L", "femur.R": "tibia.R"}
_JOINT = {j.bone: j for j in JOINTS}
# hinge angles below this may be hyperextension rather than flexion (rad)
_HYPEREXTENSION_BAND = np.deg2rad(20.0)


def _unit(v):
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.maximum(n, 1e-12)


def _bone_dir(points, bone):
    a, b = names.BONE_ENDS[bone]
    return _unit(points[..., _P[b], :] - points[..., _P[a], :])


def _signed_angle(u, v, axis):
    """Angle from u to v about axis (all (..., 3); u, v perpendicular to axis)."""
    return np.arctan2(np.einsum("...i,...i", np.cross(u, v), axis),
                      np.einsum("...i,...i", u, v))


def _root_frame(points):
    x = _unit(points[..., _P["hip.L"], :] - points[..., _P["hip.R"], :])
    back = _bone_dir(points, "back")
    z = _unit(back - np.einsum("...i,...i", back, x)[..., None] * x)
    y = np.cross(z, x)
    return np.stack([x, y, z], axis=-1)


def _root_angles(R):
    """(yaw, pitch, roll) with R = Rz(yaw) Exp(pitch x + roll y)."""
    b = R[..., :, 2]
    w = rot.minimal_rotation_vector([0.0, 0.0, 1.0], b)
    S = _exp(w)
    T = np.swapaxes(S, -1, -2) @ R
    yaw = np.arctan2(T[..., 1, 0], T[..., 0, 0])
    c, s = np.cos(-yaw), np.sin(-yaw)
    # s = Rz(-yaw) w (w is horizontal)
    pitch = c * w[..., 0] - s * w[..., 1]
    roll = s * w[..., 0] + c * w[..., 1]
    return yaw, pitch, roll


def _exp(w):
    return rot.exp_map(rot.NUMPY, w[..., 0], w[..., 1], w[..., 2])


def inverse_kinematics(points, lengths=None, clip_to_limits=False):
    """Generalized coordinates reproducing the bone directions of ``points``.

    Parameters
    ----------
    points : array_like, shape (..., 18, 3)
        World positions of ``names.POINTS`` (m).
    lengths : ignored, accepted for symmetry with ``forward_kinematics``.
    clip_to_limits : bool
        Clip the joint angles into ``DOF_LOWER``/``DOF_UPPER``.

    Returns
    -------
    ndarray, shape (..., N_DOFS)
        Yaw and twists are unwrapped along the first axis when ``points`` has
        more than one pose, so a turning motion stays continuous.
    """
    P = np.asarray(points, float)
    if P.shape[-2:] != (len(names.POINTS), 3):
        raise ValueError(f"points: expected shape (..., 18, 3), got {P.shape}")
    batch = P.shape[:-2]
    q = _inverse_kinematics_flat(P.reshape((-1,) + P.shape[-2:])).reshape(batch + (N_DOFS,))
    if q.ndim >= 2:
        q[..., _TWIST_LIKE] = np.unwrap(q[..., _TWIST_LIKE], axis=0)
    if clip_to_limits:
        q = np.clip(q, DOF_LOWER, DOF_UPPER)
    return q


# -- batched evaluation ------------------------------------------------------
# The joints are evaluated level by level down the tree (every joint of a
# level has its parent's orientation ready), all joints of a level and kind in
# one set of array operations: the signs' candidate scoring calls this ~20
# times per solve on small batches, where per-joint numpy calls cost more
# than the arithmetic.  Same formulas as the per-joint reference
# (:func:`_inverse_kinematics_reference`; the tests check they agree).

_C1, _C2 = [1, 2, 0], [2, 0, 1]


def _cross(a, b):
    return a[..., _C1] * b[..., _C2] - a[..., _C2] * b[..., _C1]


def _dot(a, b):
    return np.einsum("...i,...i->...", a, b)


def _units(v):
    return v / np.maximum(np.sqrt(_dot(v, v)), 1e-12)[..., None]


def _tmatvec(R, v):
    """``R^T v`` for (..., 3, 3) and (..., 3)."""
    return np.einsum("...ki,...k->...i", R, v)


# K(w) = w[..., _SKEW] * _SKEW_SIGN (the cross-product matrix, flattened)
_SKEW = [0, 2, 1, 2, 0, 0, 1, 0, 0]
_SKEW_SIGN = np.array([0.0, -1.0, 1.0, 1.0, 0.0, -1.0, -1.0, 1.0, 0.0])
_EYE9 = np.eye(3).ravel()


def _exp_batch(w):
    """Rotation matrices (..., 3, 3) of rotation vectors (..., 3) (as ``rotations.exp_map``).

    Rodrigues' formula as ``(1 - b t^2) I + a K + b w w^T`` (``K^2 = w w^T - t^2 I``).
    """
    t2 = _dot(w, w)
    small = t2 < rot._SMALL_THETA2
    t = np.sqrt(np.where(small, rot._SMALL_THETA2, t2))
    half = 0.5 * t
    sinc_half = np.sin(half) / half
    a = np.where(small, 1.0 - t2 / 6.0 + t2 * t2 / 120.0, np.sin(t) / t)
    b = np.where(small, 0.5 - t2 / 24.0 + t2 * t2 / 720.0, 0.5 * sinc_half * sinc_half)
    ww = (w[..., :, None] * w[..., None, :]).reshape(w.shape[:-1] + (9,))
    M = b[..., None] * ww + a[..., None] * (w[..., _SKEW] * _SKEW_SIGN) + (1.0 - b * t2)[..., None] * _EYE9
    return M.reshape(w.shape[:-1] + (3, 3))


def _axis_angle_batch(axis, angle):
    """Rotations (..., J, 3, 3) by ``angle`` (..., J) about constant unit axes (J, 3)."""
    K = (axis[:, _SKEW] * _SKEW_SIGN).reshape(-1, 3, 3)
    aa = axis[:, :, None] * axis[:, None, :]
    c = np.cos(angle)[..., None, None]
    return c * np.eye(3) + np.sin(angle)[..., None, None] * K + (1.0 - c) * aa


def _minimal_rotation_batch(d0, fallback, d):
    """``rotations.minimal_rotation_vector`` for per-joint rest directions d0 (J, 3)."""
    cross = _cross(np.broadcast_to(d0, d.shape), d)
    s = np.sqrt(_dot(cross, cross))
    angle = np.arctan2(s, _dot(d, d0))
    axis = np.where((s > 1e-12)[..., None], cross / np.maximum(s, 1e-300)[..., None], fallback)
    return axis * angle[..., None]


def _signed_angle_batch(u, v, axis):
    return np.arctan2(_dot(_cross(np.broadcast_to(u, v.shape), v), axis), _dot(u, v))


def _plan():
    """Levels of the joint tree and, per level and kind, the constants of its joints."""
    index = {"root": 0}
    bones = [j.bone for j in JOINTS]
    ends = np.array([(_P[names.BONE_ENDS[b][0]], _P[names.BONE_ENDS[b][1]]) for b in bones])
    level = {}
    slots = 1
    for j in JOINTS:
        parent = "root" if j.parent is None else j.parent
        level[j.bone] = 0 if j.parent is None else level[j.parent] + 1
        if j.kind == "fixed":
            index[j.bone] = index[parent]
        else:
            index[j.bone] = slots
            slots += 1
    parents = {j.parent for j in JOINTS if j.parent is not None}
    levels = []
    for lv in range(max(level.values()) + 1):
        js = [j for j in JOINTS if level[j.bone] == lv and j.kind != "fixed"]
        entry = {}
        hinge = [j for j in js if j.kind == "hinge"]
        if hinge:
            entry["hinge"] = dict(
                bone=np.array([bones.index(j.bone) for j in hinge]),
                parent=np.array([index["root" if j.parent is None else j.parent] for j in hinge]),
                slot=np.array([index[j.bone] for j in hinge]),
                # a leaf's orientation is never used
                needed=np.flatnonzero([j.bone in parents for j in hinge]),
                dof=np.array([JOINT_DOF_START[j.bone] for j in hinge]),
                d0=np.array([j.rest_direction for j in hinge], float),
                axis=np.array([j.axes[0] for j in hinge], float))
        sw = [j for j in js if j.kind in ("swing", "ball")]
        if sw:
            d0 = np.array([j.rest_direction for j in sw], float)
            fb = np.array([np.cross(d, [1.0, 0.0, 0.0] if abs(d[0]) < 0.9 else [0.0, 1.0, 0.0]) for d in d0])
            fb /= np.linalg.norm(fb, axis=-1, keepdims=True)
            ball = np.array([j.kind == "ball" for j in sw])
            entry["swing"] = dict(
                bone=np.array([bones.index(j.bone) for j in sw]),
                parent=np.array([index["root" if j.parent is None else j.parent] for j in sw]),
                slot=np.array([index[j.bone] for j in sw]),
                dof=np.array([JOINT_DOF_START[j.bone] for j in sw]),
                d0=d0, fallback=fb,
                a1=np.array([j.axes[0] for j in sw], float), a2=np.array([j.axes[1] for j in sw], float),
                needed=np.flatnonzero([j.bone in parents for j in sw]),
                # the ball joints among the needed ones (a ball joint always has a child)
                ball=np.flatnonzero(ball[[j.bone in parents for j in sw]]))
            assert all(j.bone in parents for j in sw if j.kind == "ball")
            balls = [j for j in sw if j.kind == "ball"]
            if balls:
                entry["ball"] = _ball_plan(balls, bones)
        levels.append(entry)
    twist_like = [3] + [JOINT_DOF_START[j.bone] + 2 for j in JOINTS if j.kind == "ball"]
    return levels, slots, ends, np.array(twist_like)


def _ball_plan(balls, bones):
    """Constants of the twists of ball joints (see :func:`_twist`)."""
    hinge_child = np.array([j.bone in _HINGE_CHILD for j in balls])
    target = []
    ref = []
    either = []
    foot = []
    for j in balls:
        d0 = np.asarray(j.rest_direction, float)
        if j.bone == "back":
            target.append(-1)
            ref.append([1.0, 0.0, 0.0])
            either.append(False)
        elif j.bone in _HINGE_CHILD:
            child = _JOINT[_HINGE_CHILD[j.bone]]
            target.append(bones.index(child.bone))
            ref.append(np.cross(np.asarray(child.axes[0]), d0))
            either.append(child.lower[0] < -_HYPEREXTENSION_BAND)
        else:
            target.append(-2)
            ref.append([1.0, 0.0, 0.0])
            either.append(False)
        foot.append(bones.index("metatarsal" + j.bone[-2:]) if j.bone.startswith("femur") else -1)
    foot = np.array(foot)
    ff = np.flatnonzero(foot >= 0)
    return dict(target=np.array(target), ref=np.array(ref, float), either=np.array(either),
                hinge_child=hinge_child, foot=foot[ff], foot_at=ff,
                foot_ref=np.array([_JOINT[bones[f]].rest_direction for f in foot[ff]], float))


_LEVELS, _N_SLOTS, _ENDS, _TWIST_LIKE = _plan()
_Z = np.array([0.0, 0.0, 1.0])
_Z_FALLBACK = np.cross(_Z, [1.0, 0.0, 0.0])   # as rotations.minimal_rotation_vector
_HL, _HR, _BACK = _P["hip.L"], _P["hip.R"], [_P[p] for p in names.BONE_ENDS["back"]]


def _root_frame_fast(P):
    """:func:`_root_frame` for (B, 18, 3)."""
    x = _units(P[:, _HL] - P[:, _HR])
    back = _units(P[:, _BACK[1]] - P[:, _BACK[0]])
    z = _units(back - _dot(back, x)[:, None] * x)
    return np.stack([x, _cross(z, x), z], axis=-1)


def _root_angles_fast(R):
    """:func:`_root_angles` for (B, 3, 3)."""
    w = _minimal_rotation_batch(_Z, _Z_FALLBACK, R[:, :, 2])
    T = np.swapaxes(_exp_batch(w), -1, -2) @ R
    yaw = np.arctan2(T[:, 1, 0], T[:, 0, 0])
    c, s = np.cos(-yaw), np.sin(-yaw)
    pitch = c * w[:, 0] - s * w[:, 1]
    roll = s * w[:, 0] + c * w[:, 1]
    return yaw, pitch, roll


def _inverse_kinematics_flat(P):
    """Joint angles (B, N_DOFS) of points (B, 18, 3)."""
    B = P.shape[0]
    q = np.zeros((B, N_DOFS))
    q[:, 0:3] = P[:, _P["pelvis"], :]
    R_root = _root_frame_fast(P)
    q[:, 3], q[:, 4], q[:, 5] = _root_angles_fast(R_root)
    U = _units(P[:, _ENDS[:, 1], :] - P[:, _ENDS[:, 0], :])            # (B, joints, 3)
    O = np.empty((B, _N_SLOTS, 3, 3))
    O[:, 0] = R_root
    for entry in _LEVELS:
        h = entry.get("hinge")
        if h is not None:
            Rp = O[:, h["parent"]]
            d = _tmatvec(Rp, U[:, h["bone"]])
            a = h["axis"]
            ang = _signed_angle_batch(h["d0"], d - _dot(d, a)[..., None] * a, a)
            q[:, h["dof"]] = ang
            nd = h["needed"]
            if len(nd):
                O[:, h["slot"][nd]] = Rp[:, nd] @ _axis_angle_batch(a[nd], ang[:, nd])
        sw = entry.get("swing")
        if sw is not None:
            Rp = O[:, sw["parent"]]
            d = _tmatvec(Rp, U[:, sw["bone"]])
            w = _minimal_rotation_batch(sw["d0"], sw["fallback"], d)
            q[:, sw["dof"]] = _dot(w, sw["a1"])
            q[:, sw["dof"] + 1] = _dot(w, sw["a2"])
            nd = sw["needed"]
            if len(nd):
                Rs = Rp[:, nd] @ _exp_batch(w[:, nd])
                bi = sw["ball"]
                if len(bi):
                    Rb = Rs[:, bi]
                    d0 = sw["d0"][nd][bi]
                    tw = _twist_batch(entry["ball"], d0, P, U, Rb)
                    q[:, sw["dof"][nd][bi] + 2] = tw
                    Rs[:, bi] = Rb @ _axis_angle_batch(d0, tw)
                O[:, sw["slot"][nd]] = Rs
    return q


def _twist_batch(plan, d0, P, U, R_swung):
    """Twists (B, J) of a level's ball joints (see :func:`_twist`)."""
    tgt = plan["target"]
    target = U[:, np.maximum(tgt, 0)]
    back = tgt == -1
    if back.any():
        target[:, back] = (P[:, _P["shoulder.L"], :] - P[:, _P["shoulder.R"], :])[:, None, :]
    local = _tmatvec(R_swung, target)
    along = _dot(local, d0)
    perp = local - along[..., None] * d0
    n = np.sqrt(_dot(perp, perp))
    angle = _signed_angle_batch(plan["ref"], perp, d0)
    hc = plan["hinge_child"]
    if hc.any():
        flexion = np.arctan2(n, along)
        alt = angle - np.pi * np.sign(angle)
        reference = np.zeros_like(angle)
        fa = plan["foot_at"]
        if len(fa):
            fd0 = d0[fa]
            fl = _tmatvec(R_swung[:, fa], U[:, plan["foot"]])
            fperp = fl - _dot(fl, fd0)[..., None] * fd0
            fang = _signed_angle_batch(plan["foot_ref"], fperp, fd0)
            reference[:, fa] = np.where(np.sqrt(_dot(fperp, fperp)) > 1e-6, fang, 0.0)
        closer = _angle_distance(alt, reference) < _angle_distance(angle, reference)
        flip = ((flexion < _HYPEREXTENSION_BAND) | plan["either"]) & closer & hc
        angle = np.where(flip, alt, angle)
    angle = np.where(tgt == -2, 0.0, angle)
    return np.where(n > 1e-6, angle, 0.0)


def _inverse_kinematics_reference(points, clip_to_limits=False):
    """Per-joint evaluation of :func:`inverse_kinematics` (the definition; for the tests)."""
    P = np.asarray(points, float)
    q = np.zeros(P.shape[:-2] + (N_DOFS,))
    q[..., 0:3] = P[..., _P["pelvis"], :]
    R_root = _root_frame(P)
    q[..., 3], q[..., 4], q[..., 5] = _root_angles(R_root)
    orient = {"root": R_root}
    for joint in JOINTS:
        Rp = orient["root"] if joint.parent is None else orient[joint.parent]
        i = JOINT_DOF_START[joint.bone]
        d0 = np.asarray(joint.rest_direction)
        d = np.einsum("...ji,...j->...i", Rp, _bone_dir(P, joint.bone))  # Rp^T u
        if joint.kind == "fixed":
            orient[joint.bone] = Rp
            continue
        if joint.kind == "hinge":
            a = np.asarray(joint.axes[0])
            q[..., i] = _signed_angle(np.broadcast_to(d0, d.shape),
                                      d - np.einsum("...i,i", d, a)[..., None] * a,
                                      np.broadcast_to(a, d.shape))
            Rj = rot.axis_angle(rot.NUMPY, a, q[..., i])
            orient[joint.bone] = Rp @ Rj
            continue
        w = rot.minimal_rotation_vector(d0, d)
        a1, a2 = np.asarray(joint.axes[0]), np.asarray(joint.axes[1])
        q[..., i] = w @ a1
        q[..., i + 1] = w @ a2
        S = _exp(w)
        if joint.kind == "swing":
            orient[joint.bone] = Rp @ S
            continue
        twist = _twist(joint, P, Rp @ S)
        q[..., i + 2] = twist
        orient[joint.bone] = Rp @ S @ rot.axis_angle(rot.NUMPY, d0, twist)
    if q.ndim >= 2:
        twist_like = [3] + [JOINT_DOF_START[j.bone] + 2 for j in JOINTS if j.kind == "ball"]
        q[..., twist_like] = np.unwrap(q[..., twist_like], axis=0)
    if clip_to_limits:
        q = np.clip(q, DOF_LOWER, DOF_UPPER)
    return q


def _twist(joint, P, R_swung):
    """Twist of a ball joint about its rest direction (see module docstring)."""
    d0 = np.asarray(joint.rest_direction)
    if joint.bone == "back":
        # the thorax's x axis should follow the shoulder line
        target = P[..., _P["shoulder.L"], :] - P[..., _P["shoulder.R"], :]
        ref = np.array([1.0, 0.0, 0.0])
    elif joint.bone in _HINGE_CHILD:
        child = _JOINT[_HINGE_CHILD[joint.bone]]
        target = _bone_dir(P, child.bone)
        # a positive hinge angle moves the child from d0 towards axis x d0
        ref = np.cross(np.asarray(child.axes[0]), d0)
    else:
        return np.zeros(P.shape[:-2])
    local = np.einsum("...ji,...j->...i", R_swung, target)
    perp = local - np.einsum("...i,i", local, d0)[..., None] * d0
    n = np.linalg.norm(perp, axis=-1)
    angle = _signed_angle(np.broadcast_to(ref, perp.shape), perp, np.broadcast_to(d0, perp.shape))
    if joint.bone in _HINGE_CHILD:
        # Near straight, the hinge may be slightly hyperextended rather than
        # flexed: of the two solutions (twist, twist + pi with a negative
        # hinge) take the one nearer a reference twist — for the thigh, the
        # one the foot points along; otherwise zero.
        flexion = np.arctan2(n, np.einsum("...i,i", local, d0))
        alt = angle - np.pi * np.sign(angle)
        reference = _foot_twist(joint, P, R_swung)
        # a hinge that bends both ways (the head's nod) always uses the reference
        either_way = child.lower[0] < -_HYPEREXTENSION_BAND
        closer = _angle_distance(alt, reference) < _angle_distance(angle, reference)
        angle = np.where(((flexion < _HYPEREXTENSION_BAND) | either_way) & closer, alt, angle)
    # a straight limb leaves the twist undetermined: keep zero
    return np.where(n > 1e-6, angle, 0.0)


def _angle_distance(a, b):
    return np.abs(np.angle(np.exp(1j * (a - b))))


def _foot_twist(joint, P, R_swung):
    """Thigh twist that points the foot along its rest direction (0 elsewhere)."""
    if not joint.bone.startswith("femur"):
        return np.zeros(P.shape[:-2])
    foot = _JOINT["metatarsal" + joint.bone[-2:]]
    d0 = np.asarray(joint.rest_direction)
    ref = np.asarray(foot.rest_direction)
    local = np.einsum("...ji,...j->...i", R_swung, _bone_dir(P, foot.bone))
    perp = local - np.einsum("...i,i", local, d0)[..., None] * d0
    angle = _signed_angle(np.broadcast_to(ref, perp.shape), perp, np.broadcast_to(d0, perp.shape))
    return np.where(np.linalg.norm(perp, axis=-1) > 1e-6, angle, 0.0)
