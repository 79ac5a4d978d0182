"""The keyframe stage: ``solve_keyframes(capture, log) -> Result``.

The command line (``python -m solvers reconstruct CAPTURE -o RESULT --stage
keyframes``) and the add-on find it through :mod:`solvers.stages`.  Each actor
is solved on its own; when the camera's pose or focal length is unknown, the
first actor's estimate is the camera every later actor is solved with.
"""

import dataclasses

import numpy as np
from scipy.spatial.transform import Rotation

from .. import names
from ..errors import SolveError
from ..formats import STATIC, ActorResult, Camera, Result
from ..skeleton import DOF_NAMES, segment_orientations
from .problem import build_problem
from .solve import solve_problem

__all__ = ["solve_keyframes", "solution_to_actor_result"]


def _quaternions_wxyz(q, lengths):
    R = segment_orientations(q, lengths)["root"]
    xyzw = Rotation.from_matrix(R).as_quat()
    return np.concatenate([xyzw[:, 3:], xyzw[:, :3]], axis=1)


# How well the key poses are known at 2 px annotations (one standard deviation), measured
# by benchmarks/keyframes.py (sigma 2 px, 8 keyframes): each key pose's offset along the
# camera ray after the solve is 2.6-4.1 cm; the angles are 4-10 degrees off
# (docs/design/keyframes.md, "Where the error is").  Scaled with the annotation precision.
KEY_POSE_SIGMA_AT_2PX = {"depth_m": 0.03, "lateral_px": 1.0, "angle_rad": 0.03}


def key_pose_sigma(annotation_sigma_px):
    """The result's ``key_pose_sigma`` for annotations good to ``annotation_sigma_px``.

    None for exact points (0 px): their key poses are exact (the exact-recovery
    tests), and the interpolation then holds them.
    """
    s = float(annotation_sigma_px)
    if not s > 0:
        return None
    return {k: v * s / 2.0 for k, v in KEY_POSE_SIGMA_AT_2PX.items()}


def solution_to_actor_result(actor, sol, annotation_sigma_px=None):
    """The :class:`ActorResult` of one actor's :class:`~.solve.KeyframeSolution`.

    ``annotation_sigma_px``: the precision the solve assumed; when > 0 the
    result says how uncertain its key poses are (``key_pose_sigma``).
    """
    diag = dict(sol.diagnostics)
    extra = {"sole_heights_m": {"ankle": float(sol.soles[0]), "toe": float(sol.soles[1])}}
    sigma = None if annotation_sigma_px is None else key_pose_sigma(annotation_sigma_px)
    if sigma is not None:
        extra["key_pose_sigma"] = sigma
    return ActorResult(
        name=actor.name,
        frames=sol.frames,
        joints_world=sol.points,
        root_position=sol.q[:, :3],
        root_quaternion_wxyz=_quaternions_wxyz(sol.q, sol.lengths),
        mass_kg=float(actor.mass_kg),
        bone_lengths_m={b: float(v) for b, v in zip(names.BONES, sol.lengths)},
        dof_names=list(DOF_NAMES),
        dof_values=sol.q,
        diagnostics=diag,
        extra=extra)


def _result_camera(capture, sol):
    """The camera the solve used: the capture's, completed with the estimates."""
    cam = capture.camera
    per_frame = None if cam.focal_px_per_frame is None else dict(cam.focal_px_per_frame)
    focal = cam.focal_px
    if focal is None and per_frame is None:
        focal = float(sol.focal[0])
    if cam.extrinsics is not None:
        extrinsics = dict(cam.extrinsics)
    else:
        extrinsics = {STATIC: (sol.R[0].copy(), sol.t[0].copy())}
    return Camera(focal, np.array(cam.principal_px, float), extrinsics, per_frame)


def solve_keyframes(capture, log):
    """Reconstruct the key poses, bone lengths and camera of every actor (paper §4).

    Parameters
    ----------
    capture : solvers.formats.Capture
    log : solvers.log.Log

    Returns
    -------
    solvers.formats.Result
        ``frames`` are each actor's keyframes; ``camera`` is the camera used
        (with the estimated focal length and, for an unknown static camera,
        the estimated pose in the result's world).  Each actor's diagnostics
        hold ``status``, ``message``, ``timings_s``, the reprojection error,
        ``scale_source``, ``ambiguous_bones`` and ``warnings``.

    Raises
    ------
    DocumentError
        An input the solve cannot use (too few points at a keyframe, points
        on a line, contradictory pelvis hints...), naming its field.
    SolveError
        The solve failed.
    """
    actors = []
    result_camera = None
    known = capture
    n = len(capture.actors)
    for i, actor in enumerate(capture.actors):
        sub = log.sub(i / n, (i + 1) / n)
        sub.progress(0.0, f"keyframes: {actor.name}")
        problem = build_problem(known, i)
        sol = solve_problem(problem, log=sub)
        for text in sol.diagnostics["warnings"]:
            sub.warning(f"{actor.name}: {text}")
        if sol.diagnostics["status"] != "converged":
            raise SolveError(f"{actor.name}: {sol.diagnostics['message']}")
        actors.append(solution_to_actor_result(actor, sol, problem.annotation_sigma_px))
        if result_camera is None:
            result_camera = _result_camera(capture, sol)
            if capture.camera.extrinsics is None or capture.camera.focal_px is None:
                # later actors share the first one's camera estimate
                known = dataclasses.replace(capture, camera=result_camera)
                if i + 1 < n:
                    sub.info(f"camera estimated from {actor.name}; the other actors use it")
        d = sol.diagnostics
        sub.info(f"{actor.name}: {len(sol.frames)} key poses, reprojection {d['reprojection_px_mean']:.2f} px, "
                 f"scale from {d['scale_source']}, {d['timings_s']['total']:.2f} s")
        sub.progress(1.0, f"keyframes: {actor.name} done")
    return Result(result_camera, actors)
