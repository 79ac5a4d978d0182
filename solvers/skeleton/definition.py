"""Joint structure of the skeleton model: degrees of freedom, rest pose, limits.

Body frame at rest: ``x`` to the actor's left, ``y`` to the back, ``z`` up (the
actor faces ``-y``, as Blender characters do).  Every bone hangs off a joint at
its from-point.  A segment's world orientation is its parent's orientation times
the joint rotation; the bone vector is that orientation applied to
``length * rest_direction``.

Joint kinds
-----------
``ball``   swing (exponential map of a vector perpendicular to the rest
           direction, two numbers) followed by a twist about the rest direction.
``swing``  the swing alone (clavicles, feet).
``hinge``  one angle about a fixed axis (knees, elbows, head nod).
``fixed``  no freedom (the two pelvis bones belong to the root segment).

The root has a translation (the pelvis point, world metres) and an orientation
``Rz(yaw) @ Exp(pitch * x + roll * y)``: yaw is unbounded (turning around) and
the exponential map only degenerates upside down (a swing of 180 degrees).

Right-side joints are the mirror images of the left ones (a rest direction
mirrors as a polar vector, a rotation axis as an axial vector), so the same
joint limits and sign conventions hold for both sides: positive flexion moves a
limb forward (knee: the shank backward), positive abduction moves it outward,
positive twist rotates it inward.
"""

from dataclasses import dataclass

import numpy as np

from .. import names

_DEG = np.pi / 180.0


@dataclass(frozen=True)
class Joint:
    """One joint: the bone it moves and how.

    Attributes
    ----------
    bone : str
        Bone moved by this joint (the joint sits at the bone's from-point).
    parent : str or None
        Parent bone, ``None`` when the parent is the root segment.
    kind : str
        ``"ball"``, ``"swing"``, ``"hinge"`` or ``"fixed"``.
    rest_direction : tuple of 3 floats
        Unit bone direction in the parent segment's frame at rest.
    axes : tuple of 3-tuples
        Rotation axes of the joint's angles, in the parent frame, one per dof
        (for ``ball`` the third is the rest direction: the twist).
    dof_suffixes : tuple of str
        Names of the joint's degrees of freedom (``"femur.L.flex"``...).
    lower, upper : tuple of float
        Joint limits in radians, one per dof.
    """

    bone: str
    parent: object
    kind: str
    rest_direction: tuple
    axes: tuple
    dof_suffixes: tuple
    lower: tuple
    upper: tuple


# Left and centre joints: (bone, kind, rest direction, [(suffix, axis, lo, hi) deg])
_LEFT_AND_CENTRE = (
    ("back", "ball", (0, 0, 1), [("flex", (1, 0, 0), -30, 85), ("bend", (0, 1, 0), -40, 40),
                                 ("twist", (0, 0, 1), -50, 50)]),
    ("neck", "ball", (0, 0, 1), [("flex", (1, 0, 0), -60, 70), ("bend", (0, 1, 0), -50, 50),
                                 ("twist", (0, 0, 1), -80, 80)]),
    ("head", "hinge", (0, 0, 1), [("nod", (1, 0, 0), -45, 45)]),
    ("clavicle.L", "swing", (1, 0, 0), [("elevate", (0, -1, 0), -20, 50),
                                        ("protract", (0, 0, -1), -35, 35)]),
    ("humerus.L", "ball", (0, 0, -1), [("flex", (-1, 0, 0), -90, 178),
                                       ("abduct", (0, -1, 0), -60, 178),
                                       ("twist", (0, 0, -1), -100, 100)]),
    ("radius.L", "hinge", (0, 0, -1), [("flex", (-1, 0, 0), -8, 160)]),
    ("pelvis.L", "fixed", (1, 0, 0), []),
    ("femur.L", "ball", (0, 0, -1), [("flex", (-1, 0, 0), -45, 140),
                                     ("abduct", (0, -1, 0), -40, 80),
                                     ("twist", (0, 0, -1), -60, 60)]),
    ("tibia.L", "hinge", (0, 0, -1), [("flex", (1, 0, 0), -8, 160)]),
    # The foot's rest direction is horizontal, so standing has about -25 deg of
    # "dorsiflexion" (the ankle sits higher than the ball of the foot).
    ("metatarsal.L", "swing", (0, -1, 0), [("dorsiflex", (-1, 0, 0), -95, 45),
                                           ("toe_out", (0, 0, 1), -45, 45)]),
)


def _mirror_polar(v):
    return (-v[0], v[1], v[2])


def _mirror_axial(a):
    return (a[0], -a[1], -a[2])


def _build_joints():
    by_bone = {}
    for bone, kind, rest, dofs in _LEFT_AND_CENTRE:
        by_bone[bone] = (kind, rest, dofs)
        if bone.endswith(".L"):
            by_bone[names.mirror_name(bone)] = (
                kind, _mirror_polar(rest),
                [(s, _mirror_axial(a), lo, hi) for s, a, lo, hi in dofs])
    joints = []
    for bone in names.BONES:
        kind, rest, dofs = by_bone[bone]
        joints.append(Joint(
            bone=bone, parent=names.BONE_PARENT[bone], kind=kind,
            rest_direction=tuple(float(x) for x in rest),
            axes=tuple(tuple(float(x) for x in a) for _, a, _, _ in dofs),
            dof_suffixes=tuple(s for s, _, _, _ in dofs),
            lower=tuple(lo * _DEG for _, _, lo, _ in dofs),
            upper=tuple(hi * _DEG for _, _, _, hi in dofs)))
    return tuple(joints)


JOINTS = _build_joints()
JOINT_BY_BONE = {j.bone: j for j in JOINTS}

ROOT_DOFS = ("root.tx", "root.ty", "root.tz", "root.yaw", "root.pitch", "root.roll")
DOF_NAMES = ROOT_DOFS + tuple(f"{j.bone}.{s}" for j in JOINTS for s in j.dof_suffixes)
N_DOFS = len(DOF_NAMES)
DOF_INDEX = {n: i for i, n in enumerate(DOF_NAMES)}
N_ROOT_DOFS = len(ROOT_DOFS)
ACTUATED_DOF_NAMES = DOF_NAMES[N_ROOT_DOFS:]

# first dof index of each joint
JOINT_DOF_START = {}
_i = N_ROOT_DOFS
for _j in JOINTS:
    JOINT_DOF_START[_j.bone] = _i
    _i += len(_j.dof_suffixes)
del _i, _j

_inf = np.inf
DOF_LOWER = np.array([-_inf] * 6 + [lo for j in JOINTS for lo in j.lower])
DOF_UPPER = np.array([_inf] * 6 + [hi for j in JOINTS for hi in j.upper])
# the exponential-map root swing is kept away from its 180-degree degeneracy
DOF_LOWER[4:6] = -170 * _DEG
DOF_UPPER[4:6] = 170 * _DEG

REFERENCE_HEIGHT_M = 1.75
# Bone lengths of a 1.75 m adult (metres); scaled by height / 1.75.  With the
# default heel they stand exactly 1.75 m tall (`standing_height`), so a
# capture's `height_m` and these proportions agree.
DEFAULT_BONE_LENGTHS_M = {
    "back": 0.50, "neck": 0.13, "head": 0.195,
    "clavicle.L": 0.18, "humerus.L": 0.30, "radius.L": 0.26,
    "clavicle.R": 0.18, "humerus.R": 0.30, "radius.R": 0.26,
    "pelvis.L": 0.09, "femur.L": 0.43, "tibia.L": 0.42, "metatarsal.L": 0.145,
    "pelvis.R": 0.09, "femur.R": 0.43, "tibia.R": 0.42, "metatarsal.R": 0.145,
}
# Height of the sole below the ankle (heel) and below the toe point (ball of
# the foot) for a 1.75 m adult, metres.
DEFAULT_SOLE_HEIGHTS_M = {"ankle": 0.075, "toe": 0.02}
# What a trainer's or a running shoe adds under the heel and the ball (m). The OpenSim
# walker and runner stand 3.2 / 2.4 cm (heel) and 3.0 / 5.7 cm (ball) above the bare-foot
# default at their heights; given as that default + 3 / 3 cm, their key poses came to
# 3.1 cm (walk, seeds 0-2; 3.2 with their own soles, 6.7 estimated) and 14.8 cm (run; 11.3
# with their own, 33.0 estimated). 3 / 2 cm did as well on the key poses but left the
# runner's toes 8 cm above their floor at a toe-off, and its interpolation failed
# (docs/design/keyframes.md, "Session 24").
SHOE_LIFT_M = {"ankle": 0.03, "toe": 0.03}


def default_bone_lengths(height_m=REFERENCE_HEIGHT_M):
    """Anthropometric bone lengths (17,) in metres, in ``names.BONES`` order."""
    s = float(height_m) / REFERENCE_HEIGHT_M
    return np.array([DEFAULT_BONE_LENGTHS_M[b] * s for b in names.BONES])


def default_sole_heights(height_m=REFERENCE_HEIGHT_M):
    """Heel and ball-of-foot heights below the ankle and toe points (m)."""
    s = float(height_m) / REFERENCE_HEIGHT_M
    return {k: v * s for k, v in DEFAULT_SOLE_HEIGHTS_M.items()}


def standing_height(lengths, heel_height_m):
    """Height of the top of the head above the soles in the rest pose (m).

    Parameters
    ----------
    lengths : array_like, shape (17,)
        Bone lengths in ``names.BONES`` order (m).
    heel_height_m : float
        Height of the heel sole below the ankle point (m).
    """
    L = dict(zip(names.BONES, np.asarray(lengths, float)))
    return (L["femur.L"] + L["tibia.L"] + heel_height_m
            + L["back"] + L["neck"] + L["head"])
