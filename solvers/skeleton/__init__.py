"""The 18-point, 17-bone skeleton model: joints, kinematics, inertia."""

from .definition import (  # noqa: F401
    ACTUATED_DOF_NAMES, DOF_INDEX, DOF_LOWER, DOF_NAMES, DOF_UPPER, JOINT_BY_BONE,
    JOINT_DOF_START, JOINTS, N_DOFS, N_ROOT_DOFS, ROOT_DOFS, SHOE_LIFT_M, default_bone_lengths,
    default_sole_heights, standing_height)
from .kinematics import (  # noqa: F401
    casadi_fk_function, forward_kinematics, segment_orientations)
