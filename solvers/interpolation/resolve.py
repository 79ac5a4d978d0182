"""Re-solving a segment from a previous result (paper §5.3, refinement).

:func:`resolve_actor` (through ``pipeline.interpolate(..., warm_start=previous,
frames=(lo, hi))``) re-solves only the segments between keyframes that
overlap frames ``lo..hi`` and returns the previous motion with those frames
replaced:

* no keyframe stage: the bone lengths, sole heights, mass and camera are the
  previous result's, held fixed; the key poses are the previous result's
  poses at the keyframes;
* a keyframe the previous result did not have (a secondary keyframe, not a
  segment boundary in ``diagnostics["segments"]``), or one named in
  ``refit_keys``, gets its pose from :func:`fit_key_pose`: the previous pose
  at that frame fitted to the frame's observations with the lengths fixed and
  its ground contacts held where they were;
* every re-solved segment starts IPOPT from the previous motion
  (:func:`warm_start_vector`: its dofs as spline controls, its contact forces
  as friction-cone coefficients) with a small initial barrier parameter;
* segment ends that join segments not re-solved keep their key poses, so the
  motion stays continuous there (positions; velocities may jump as at any
  keyframe, reported in ``velocity_jump_at_keyframes_max``);
* rows outside the re-solved frames are the previous result's arrays
  unchanged (the same numbers, written the same way).

The previous result must hold a physics motion at every frame from the first
to the last keyframe (an ``interpolation`` result).
"""

import time
from dataclasses import replace

import numpy as np
from scipy.optimize import least_squares, nnls

from .. import names
from ..formats import ActorResult, Result
from ..formats.result import CONVERGED
from ..log import Cancelled
from ..skeleton import DOF_LOWER, DOF_NAMES, DOF_UPPER, N_DOFS, forward_kinematics
from . import framemodel
from .discrepancy import segment_accel_weights, weight_within
from .layout import Layout, initial_guess
from .problem import SOURCES, ProblemError, Settings, build_problem, clip_phases
from .weight_balance import balance_diagnostics

__all__ = ["ResolveInputError", "resolve", "resolve_actor", "segments_overlapping",
           "fit_key_pose", "warm_start_vector", "previous_keyframes", "WARM_IPOPT"]

_P = names.POINT_INDEX
G = 9.81
# A warm start sits near the optimum: a small initial barrier and bound multipliers
# from it (measured on a 21-frame CMU segment, no change: 7 iterations against 21
# with IPOPT's defaults from the same point and 13 from the linear start).
# Two settled iterations instead of three end it (measured on the refine benchmark's
# drag, 21 frames: 10 -> 9 iterations, 0.437 -> 0.387 s in one process, the motion
# within 3e-4 rad of the three-iteration one; one iteration: 9e-4 rad, 0.368 s).
# The start is kept where it is: IPOPT moves a start at its bounds (forces at zero,
# joints at their limits) inside by bound_push / bound_frac, 1e-2 by default, which left
# the constraints violated by up to 3e-2 at a relaxed pass's start (measured, session 14:
# the drag 11 -> 8 iterations; table 1 with estimated key poses the same to 0.01 cm).
WARM_IPOPT = {"mu_init": 1e-3, "bound_mult_init_method": "mu-based", "acceptable_iter": 2,
              "bound_push": 1e-6, "bound_frac": 1e-6}
# Single-frame key-pose fit: pixel noise, pull to the previous pose (rad, m), and
# how firmly a ground contact keeps its place (m).
_FIT_NOISE_PX = 2.0
_FIT_PRIOR = 0.5
_FIT_CONTACT_M = 0.002


class ResolveInputError(ValueError):
    """A re-solve request the inputs cannot honour.

    Attributes
    ----------
    field : str
        What is wrong: ``"frames"`` (the range) or ``"previous"`` (the
        previous result).
    """

    def __init__(self, field, message):
        super().__init__(message)
        self.field = field


# ---------------------------------------------------------------- inputs

def _dofs(prev, name):
    if prev.dof_values is None or not len(prev.dof_names):
        raise ResolveInputError("previous", f"actor {name!r} has no dofs: re-solve needs a result "
                                            "of this version's solvers")
    missing = [d for d in DOF_NAMES if d not in prev.dof_names]
    if missing:
        raise ResolveInputError("previous", f"actor {name!r} lacks dof {missing[0]}: it was not "
                                            "made by this version's solvers")
    cols = [prev.dof_names.index(d) for d in DOF_NAMES]
    return np.asarray(prev.dof_values, float)[:, cols]


def _check_previous(prev, name, first, last):
    frames = [int(f) for f in prev.frames]
    have = set(frames)
    gap = next((f for f in range(first, last + 1) if f not in have), None)
    if gap is not None:
        raise ResolveInputError("previous", f"actor {name!r} has no motion at frame {gap}: re-solving "
                                            "a segment needs a physics result over every frame "
                                            f"{first}..{last} (interpolate the whole clip first)")
    if not all(b > a for a, b in zip(frames, frames[1:])):
        raise ResolveInputError("previous", f"actor {name!r}: frames are not increasing")
    from ..skeleton import ACTUATED_DOF_NAMES
    if list(prev.torque_names) and sorted(prev.torque_names) != sorted(ACTUATED_DOF_NAMES):
        raise ResolveInputError("previous", f"actor {name!r}: its torques are not this version's")


def previous_keyframes(prev, capture_keys):
    """Keyframes the previous motion was solved with: the ends of its segments
    (``diagnostics["segments"]``), or every capture keyframe when it has none."""
    segs = prev.diagnostics.get("segments") if isinstance(prev.diagnostics, dict) else None
    keys = set()
    if isinstance(segs, list):
        for s in segs:
            fr = s.get("frames") if isinstance(s, dict) else None
            if isinstance(fr, list) and len(fr) == 2:
                keys.update(int(v) for v in fr)
    return keys if keys else set(int(k) for k in capture_keys)


def segments_overlapping(prob, lo, hi):
    """Indices of the segments of ``prob`` that frames ``lo..hi`` touch.

    A range of several frames takes the segments it overlaps (sharing only an
    end keyframe does not count); a single frame takes every segment holding
    it (both segments of a keyframe).
    """
    out = []
    for i in range(prob.n_segments):
        a, b = prob.segment_frames(i)
        if (lo < hi and a < hi and b > lo) or (lo == hi and a <= lo <= b):
            out.append(i)
    return out


# ---------------------------------------------------------------- key pose of one frame

def fit_key_pose(q0, lengths, camera, observations, contacts=()):
    """Pose of one frame from its observations, the bone lengths held fixed.

    Parameters
    ----------
    q0 : ndarray (37,)
        Start and weak prior (the previous motion at that frame).
    lengths : ndarray (17,)
    camera : (R (3, 3), t (3,), focal float, principal (2,))
    observations : list of (point index, uv (2,), weight)
        The frame's observations (weights as the interpolation's: source
        weight times the observation's own).
    contacts : list of (point index, xyz (3,))
        Points that must stay at a place (a ground contact's point at its
        place; fixed contacts).

    Returns
    -------
    q : ndarray (37,)
    px : float
        Mean reprojection error of the observations (px).
    """
    from ..keyframes.fit import fk_with_jacobian
    R, t, f, c = camera
    R, t, c = np.asarray(R, float), np.asarray(t, float), np.asarray(c, float)
    q0 = np.clip(np.asarray(q0, float), DOF_LOWER, DOF_UPPER)
    L = np.asarray(lengths, float)
    obs_j = np.array([j for j, _, _ in observations], int)
    obs_uv = np.array([uv for _, uv, _ in observations], float).reshape(-1, 2)
    obs_w = np.sqrt(np.array([w for _, _, w in observations], float)) / _FIT_NOISE_PX
    con_j = np.array([j for j, _ in contacts], int)
    con_x = np.array([x for _, x in contacts], float).reshape(-1, 3)

    def project(X, JX):
        Xc = X @ R.T + t
        z = Xc[:, 2:3]
        uv = f * Xc[:, :2] / z + c
        # d uv / d X through the camera
        JXc = np.einsum("ab,jbk->jak", R, JX)
        duv = f * (JXc[:, :2] / z[:, :, None] - Xc[:, :2, None] * JXc[:, 2:3] / z[:, :, None] ** 2)
        return uv, duv

    def fun_jac(q):
        X, J = fk_with_jacobian(q[None], L)
        X, J = X[0], J[0][:, :N_DOFS].reshape(len(names.POINTS), 3, N_DOFS)
        uv, duv = project(X, J)
        r_img = ((uv[obs_j] - obs_uv) * obs_w[:, None]).ravel()
        J_img = (duv[obs_j] * obs_w[:, None, None]).reshape(-1, N_DOFS)
        r_con = ((X[con_j] - con_x) / _FIT_CONTACT_M).ravel()
        J_con = (J[con_j] / _FIT_CONTACT_M).reshape(-1, N_DOFS)
        r_pri = (q - q0) / _FIT_PRIOR
        return (np.concatenate([r_img, r_con, r_pri]),
                np.vstack([J_img, J_con, np.eye(N_DOFS) / _FIT_PRIOR]))

    cache = {}

    def fun(q):
        cache["r"], cache["J"] = fun_jac(q)
        cache["q"] = q.copy()
        return cache["r"]

    def jac(q):
        if "q" not in cache or not np.array_equal(cache["q"], q):
            fun(q)
        return cache["J"]

    lo = np.minimum(DOF_LOWER, q0)
    hi = np.maximum(DOF_UPPER, q0)
    # least_squares wants strictly feasible starts: nudge dofs sitting on a bound
    start = np.clip(q0, lo + 1e-9 * (hi > lo), hi - 1e-9 * (hi > lo))
    res = least_squares(fun, start, jac=jac, bounds=(lo, hi), method="trf", x_scale="jac",
                        max_nfev=60, ftol=1e-10, xtol=1e-10)
    q = res.x
    X = forward_kinematics(q, L)
    Xc = X @ R.T + t
    uv = f * Xc[:, :2] / Xc[:, 2:3] + c
    px = float(np.linalg.norm(uv[obs_j] - obs_uv, axis=1).mean()) if len(obs_j) else 0.0
    return q, px


def _frame_observations(capture_actor, frame, settings):
    o = capture_actor.observations
    m = o.frame == int(frame)
    out = []
    for p, x, s, wt in zip(o.point[m], o.uv[m], o.source[m], o.weight[m]):
        if np.all(np.isfinite(x)) and wt > 0 and str(s) in SOURCES:
            out.append((int(p), np.asarray(x, float), float(wt) * float(settings.source_weights.get(str(s), 1.0))))
    return out


def _frame_contacts(capture_actor, frame, X_prev):
    """Contact points at ``frame`` held where the previous motion had them."""
    out = []
    for c in capture_actor.contacts:
        if c.kind in ("ground", "fixed") and c.start <= frame <= c.end:
            j = _P[c.points[0]]
            out.append((j, X_prev[j].copy()))
    return out


# ---------------------------------------------------------------- warm start

def warm_start_vector(prob, seg, q, contact_forces):
    """IPOPT's start for ``seg`` from a previous motion.

    Parameters
    ----------
    prob : ActorProblem
    seg : Segment
    q : ndarray (seg.n, 37)
        Previous dofs at the segment's frames.
    contact_forces : list of ContactForce
        The previous result's contact forces (a ball's force is shared with its toe
        tip as the stored centre of pressure says).

    Returns
    -------
    x0 : ndarray (nx,)
    """
    lay = Layout(seg, prob.dt, prob.settings)
    x = initial_guess(prob, seg, lay, q)      # controls and unknown contact places from q
    D = framemodel.friction_basis(prob.settings.mu)
    mg = prob.mass_kg * G
    X = forward_kinematics(q, prob.lengths)
    by_point = {c.point: ({int(f): i for i, f in enumerate(c.frames)}, c) for c in contact_forces}
    tip_of_toe = {toe: tip for tip, toe in framemodel.TIP_OF.items()}
    for t, frame in enumerate(seg.frames):
        for k, p in enumerate(framemodel.APPLY_POINTS):
            if lay.beta_idx[t, k, 0] < 0 or p in framemodel.TIP_OF or p not in by_point:
                continue
            index, cf = by_point[p]
            i = index.get(int(frame))
            if i is None:
                continue
            total = np.asarray(cf.force[i], float) / mg
            share = 0.0
            kt = None
            if p in tip_of_toe:
                kt = framemodel.APPLY_POINTS.index(tip_of_toe[p])
                side = p[-2:]
                h = prob.sole_height(p)
                ball = X[t, _P[p]].copy()
                ball[2] -= h
                tip = framemodel.tip_position(X[t, _P[p]], X[t, _P["ankle" + side]], prob.lengths, side,
                                              prob.sole["toe"], prob.toe_rest(), prob.tip_fraction)
                d = tip - ball
                share = float(np.clip(np.dot(np.asarray(cf.position[i]) - ball, d) / max(d @ d, 1e-12), 0, 1))
                if lay.beta_idx[t, kt, 0] < 0:
                    share = 0.0
            x[lay.beta_idx[t, k]] = nnls(D, (1.0 - share) * total)[0]
            if kt is not None and lay.beta_idx[t, kt, 0] >= 0:
                x[lay.beta_idx[t, kt]] = nnls(D, share * total)[0]
        for j, p in enumerate(lay.fixed_points):
            if lay.ffix_idx[t, j, 0] >= 0 and p in by_point:
                index, cf = by_point[p]
                i = index.get(int(frame))
                if i is not None:
                    x[lay.ffix_idx[t, j]] = np.asarray(cf.force[i], float) / mg
    return x


# ---------------------------------------------------------------- sub-problem

def _restrict(prob, a, b):
    """``prob`` over frames ``a..b`` (keyframes): phases clipped, places kept."""
    ia, ib = prob.index(a), prob.index(b) + 1
    keep = (prob.key_frames >= a) & (prob.key_frames <= b)

    def clip(phases):
        return clip_phases(phases, a, b)

    flights = [(max(s, a), min(e, b)) for s, e in prob.flights if max(s, a) <= min(e, b)]
    return replace(prob, frames=prob.frames[ia:ib].copy(), key_frames=prob.key_frames[keep].copy(),
                   key_q=prob.key_q[keep].copy(), cam_R=prob.cam_R[ia:ib], cam_t=prob.cam_t[ia:ib],
                   cam_f=prob.cam_f[ia:ib], cam_c=prob.cam_c[ia:ib], uv=prob.uv[ia:ib], w=prob.w[ia:ib],
                   ground=clip(prob.ground), fixed=clip(prob.fixed), distance=clip(prob.distance),
                   flights=flights, warnings=list(prob.warnings))


def _forces_at(actor, frames):
    """Total contact force (3,) of a result's actor at each of ``frames``, units of m g."""
    mg = actor.mass_kg * G
    out = {}
    for f in frames:
        F = np.zeros(3)
        for cf in actor.contact_forces:
            hit = np.flatnonzero(np.asarray(cf.frames) == int(f))
            if len(hit):
                F += np.asarray(cf.force, float)[hit[0]]
        out[int(f)] = F / mg
    return out


def _key_result(previous, prev, name, key_frames, key_q):
    """A keyframe-stage-like result: the key poses, the previous lengths, soles, camera."""
    X = forward_kinematics(key_q, _lengths(prev))
    actor = ActorResult(name=name, frames=np.asarray(key_frames, np.int64), joints_world=X,
                        root_position=key_q[:, :3], root_quaternion_wxyz=np.tile([1.0, 0, 0, 0], (len(key_q), 1)),
                        mass_kg=prev.mass_kg, bone_lengths_m=dict(prev.bone_lengths_m),
                        dof_names=list(DOF_NAMES), dof_values=key_q, diagnostics={},
                        extra={k: v for k, v in prev.extra.items() if k == "sole_heights_m"})
    return Result(previous.camera, [actor])


def _lengths(prev):
    try:
        return np.array([float(prev.bone_lengths_m[b]) for b in names.BONES])
    except KeyError as e:
        raise ResolveInputError("previous", f"actor {prev.name!r} has no length for bone {e.args[0]}") from None


# ---------------------------------------------------------------- the entry point

def resolve(capture, previous, frames, log, settings=None, physics=True, refit_keys=()):
    """Every actor of ``capture`` re-solved over ``frames`` from ``previous``; see the module."""
    from ..formats import Capture
    if not isinstance(capture, Capture):
        raise TypeError("capture: expected a solvers.formats.Capture")
    if not isinstance(previous, Result):
        raise TypeError("warm_start: expected a solvers.formats.Result")
    lo, hi = _range(frames)
    settings = (settings or Settings()).validate()
    n = len(capture.actors)
    actors = []
    for k, actor in enumerate(capture.actors):
        actors.append(resolve_actor(capture, previous, actor.name, lo, hi, log.sub(k / n, (k + 1) / n),
                                    settings, physics, refit_keys))
    return Result(previous.camera, actors, dict(previous.extra))


def _range(frames):
    try:
        lo, hi = (int(v) for v in frames)
    except (TypeError, ValueError):
        raise ResolveInputError("frames", f"expected two frame numbers LO..HI, got {frames!r}") from None
    if lo > hi:
        raise ResolveInputError("frames", f"{lo}..{hi}: LO must not exceed HI")
    return lo, hi


def resolve_actor(capture, previous, name, lo, hi, log, settings=None, physics=True, refit_keys=()):
    """Re-solve one actor's segments overlapping ``lo..hi``; returns its merged :class:`ActorResult`.

    Raises
    ------
    ResolveInputError
        The range is outside the keyframes, or the previous result cannot seed it.
    Cancelled
    """
    from .pipeline import _assemble, _disagreement_message
    from .resimulate import resimulate

    t0 = time.perf_counter()
    settings = settings or Settings()
    actor = capture.actor(name)
    try:
        prev = previous.actor(name)
    except KeyError:
        raise ResolveInputError("previous", f"has no actor {name!r}") from None
    keys = sorted(int(k) for k in actor.keyframes)
    if len(keys) < 2:
        raise ResolveInputError("frames", f"actor {name!r} has {len(keys)} keyframe(s); two are needed")
    if lo < keys[0] or hi > keys[-1]:
        raise ResolveInputError("frames", f"{lo}..{hi} is outside actor {name!r}'s keyframes "
                                          f"{keys[0]}..{keys[-1]}")
    _check_previous(prev, name, keys[0], keys[-1])
    q_all = _dofs(prev, name)
    row = {int(f): i for i, f in enumerate(prev.frames)}
    lengths = _lengths(prev)

    # key poses: the previous motion's, re-fitted where the keyframe is new or asked for
    old_keys = previous_keyframes(prev, keys)
    key_q = np.array([q_all[row[k]] for k in keys])
    # the span the range re-solves (keyframes a..b), as segments_overlapping will find it
    a_guess = max([k for k in keys if k <= lo] or [keys[0]])
    b_guess = min([k for k in keys if k >= hi] or [keys[-1]])
    if lo == hi and lo in keys:
        i = keys.index(lo)
        a_guess, b_guess = keys[max(i - 1, 0)], keys[min(i + 1, len(keys) - 1)]
    refit = {int(k) for k in refit_keys} | {k for k in keys if k not in old_keys}
    refit = sorted(k for k in refit if k in keys and (a_guess < k < b_guess or
                                                      (k == keys[0] == a_guess) or (k == keys[-1] == b_guess)))
    for k in refit:
        log.check_cancelled()
        qk = q_all[row[k]]
        Xk = forward_kinematics(qk, lengths)
        cam = _camera_at(previous.camera, capture.camera, k)
        obs = _frame_observations(actor, k, settings)
        if not obs:
            continue
        qn, px = fit_key_pose(qk, lengths, cam, obs, _frame_contacts(actor, k, Xk))
        key_q[keys.index(k)] = qn
        log.info(f"actor {name!r}: key pose at frame {k} fitted to its {len(obs)} observations "
                 f"({px:.2f} px), bone lengths held")
    t_keys = time.perf_counter() - t0

    try:
        prob = build_problem(capture, _key_result(previous, prev, name, keys, key_q), name, settings)
    except ProblemError as e:
        log.error(f"actor {name!r}: {e}")
        return _unchanged(prev, e.status, str(e))
    chosen = segments_overlapping(prob, lo, hi)
    if not chosen:
        raise ResolveInputError("frames", f"{lo}..{hi} touches no segment of actor {name!r}")
    a, b = prob.segment_frames(chosen[0])[0], prob.segment_frames(chosen[-1])[1]
    sub = _restrict(prob, a, b)
    if sub.settings.force_rate_weight:
        # the re-solved span's ends meet the neighbours' forces (Segment.end_forces)
        sub = replace(sub, key_forces=_forces_at(prev, [f for f in (a, b) if keys[0] < f < keys[-1]]))
    for w in sub.warnings:
        log.warning(f"actor {name!r}: {w}")
    t_build = time.perf_counter() - t0 - t_keys

    # warm starts: the previous motion, bent linearly onto re-fitted key poses
    n_seg = sub.n_segments
    starts = []
    for j in range(n_seg):
        seg = sub.segment(j)
        rows = [row[int(f)] for f in seg.frames]
        q_prev = q_all[rows].copy()
        kf = [0] + [t for t, _ in seg.interior_keys] + [seg.n - 1]
        kq = [seg.q_start] + [v for _, v in seg.interior_keys] + [seg.q_end]
        delta = np.array([kq[i] - q_prev[t] for i, t in enumerate(kf)])
        s = np.arange(seg.n)
        q_prev += np.stack([np.interp(s, kf, delta[:, d]) for d in range(N_DOFS)], axis=1)
        starts.append(warm_start_vector(sub, seg, q_prev, prev.contact_forces))
    # a segment the previous solve loosened or relaxed (discrepancy.py, relax.py) keeps its weight
    solved_at = segment_accel_weights(prev.diagnostics.get("segments"), sub.settings.accel_weight)
    weights = [weight_within(solved_at, sub.segment_frames(j)) for j in range(n_seg)]
    solutions = _solve_all(sub, starts, physics, log, weights)
    t_solve = time.perf_counter() - t0 - t_keys - t_build
    report = resimulate(sub, solutions)
    part = _assemble(sub, solutions, report, None,
                     {"keys": t_keys, "build": t_build, "solve": t_solve})
    part.extra.pop("_cameras", None)
    last = keys[-1]
    replaced = [f for f in range(a, b + 1) if f < b or b == last]
    merged = merge_frames(prev, part, replaced, time.perf_counter() - t0, (a, b))
    d = merged.diagnostics
    # the weight the forces carry is the whole clip's: counted again over the merged motion;
    # a re-solve runs no velocity pass (the span's keyframes meet in position), so the first
    # solve's record of one no longer describes the motion
    d.pop("velocity_pass", None)
    d.update(balance_diagnostics(merged.frames, _dofs(merged, name), prob.lengths, prob.params, prob.mass_kg,
                                 prob.dt, keys, merged.contact_forces, G))
    for far in part.diagnostics.get("image_disagreement") or []:
        log.warning(_disagreement_message(name, far, sub.settings.noise_px))
    if d["status"] == CONVERGED:
        log.info(f"actor {name!r}: frames {a}..{b} re-solved ({n_seg} segment(s), "
                 f"{sum(s.iterations for s in solutions)} iterations), bone lengths held; "
                 f"reprojection {part.diagnostics['reprojection_px_mean']:.2f} px there")
    else:
        log.error(f"actor {name!r}: {d['status']}: {d['message']}")
    return merged


def _solve_all(prob, starts, physics, log, accel_weights=None):
    """Solve the segments of ``prob`` from ``starts``, one after the other.

    In this process: measured on the 2 shared cores, forking a worker per segment
    (as ``solve.solve_segments`` does) made a two-segment re-solve slower (1.85 s
    against 1.3 s), the fork of the solver process costing more than it saved.
    """
    from .transcription import solve_segment
    n = len(starts)
    results = []
    for j, x0 in enumerate(starts):
        log.check_cancelled()
        w = (accel_weights or [None] * n)[j]
        pj = prob if w is None else replace(prob, settings=replace(prob.settings, accel_weight=w))
        sol = solve_segment(pj, pj.segment(j), cancel=log.cancelled, physics=physics, x_init=x0,
                            ipopt_options=dict(WARM_IPOPT))
        if w is not None:
            sol.stats["accel_weight"] = w
        if sol.status == "cancelled":
            raise Cancelled("cancelled by the user")
        results.append(sol)
        log.progress(0.9 * (j + 1) / n, f"segment {j + 1}/{n} (frames {sol.frames[0]}..{sol.frames[-1]}): "
                                        f"{sol.status}, {sol.iterations} iterations, {sol.seconds:.2f} s")
    return results


def _camera_at(result_camera, capture_camera, frame):
    for cam in (result_camera, capture_camera):
        if cam is None:
            continue
        try:
            pose = cam.pose(frame)
        except KeyError:
            pose = None
        focal = cam.focal(frame)
        if pose is not None and focal is not None:
            return pose[0], pose[1], float(focal), np.asarray(cam.principal_px, float)
    raise ResolveInputError("previous", f"its camera has no pose or focal length at frame {frame}")


def _unchanged(prev, status, message):
    d = dict(prev.diagnostics)
    d.update(status=status, message=message)
    return replace(prev, diagnostics=d)


# ---------------------------------------------------------------- merging

def merge_frames(prev, part, replaced, seconds, span):
    """``prev`` with the rows of frames ``replaced`` taken from ``part``.

    Every other row is the previous array's row itself; bone lengths, mass,
    names and extra fields are the previous ones.
    """
    frames = np.asarray(prev.frames)
    rep = np.isin(frames, replaced)
    prow = {int(f): i for i, f in enumerate(part.frames)}
    src = np.array([prow[int(f)] for f in frames[rep]], int)

    def put(old, new):
        out = np.array(old, copy=True)
        out[rep] = np.asarray(new)[src]
        return out

    quat_new = np.asarray(part.root_quaternion_wxyz, float).copy()
    first = np.flatnonzero(rep)[0] if rep.any() else None
    if first is not None and quat_new[src[0]] @ np.asarray(prev.root_quaternion_wxyz)[first] < 0:
        quat_new = -quat_new   # the previous hemisphere at the first replaced frame
    cols = [list(part.dof_names).index(d) for d in prev.dof_names]
    tcols = [list(part.torque_names).index(d) for d in prev.torque_names]
    dofs = put(prev.dof_values, np.asarray(part.dof_values)[:, cols])
    torques = put(prev.torque_values, np.asarray(part.torque_values)[:, tcols]) if tcols else \
        np.array(prev.torque_values, copy=True)

    from ..formats import ContactForce
    new_by_point = {c.point: c for c in part.contact_forces}
    contacts = []
    seen = set()
    for c in list(prev.contact_forces) + [c for c in part.contact_forces
                                          if c.point not in {p.point for p in prev.contact_forces}]:
        if c.point in seen:
            continue
        seen.add(c.point)
        old = next((p for p in prev.contact_forces if p.point == c.point), None)
        parts = []
        if old is not None:
            keep = ~np.isin(old.frames, replaced)
            parts.append((old.frames[keep], old.position[keep], old.force[keep]))
        new = new_by_point.get(c.point)
        if new is not None:
            take = np.isin(new.frames, replaced)
            parts.append((new.frames[take], new.position[take], new.force[take]))
        f = np.concatenate([p[0] for p in parts])
        if not len(f):
            continue
        o = np.argsort(f, kind="stable")
        contacts.append(ContactForce(c.point, f[o], np.concatenate([p[1] for p in parts])[o],
                                     np.concatenate([p[2] for p in parts])[o]))

    d_old, d_new = prev.diagnostics, part.diagnostics
    d = dict(d_old)
    per_old = d_old.get("reprojection_px_per_frame")
    per_new = d_new.get("reprojection_px_per_frame")
    if isinstance(per_old, list) and len(per_old) == len(frames) and isinstance(per_new, list):
        per = list(per_old)
        for i in np.flatnonzero(rep):
            per[i] = per_new[prow[int(frames[i])]]
        d["reprojection_px_per_frame"] = per
        vals = [v for v in per if isinstance(v, (int, float)) and np.isfinite(v)]
        if vals:
            d["reprojection_px_mean"] = float(np.mean(vals))
    a, b = span
    segs = [s for s in (d_old.get("segments") or [])
            if isinstance(s, dict) and not (a <= s.get("frames", [0, 0])[0] and s.get("frames", [0, 0])[1] <= b)]
    segs += list(d_new.get("segments") or [])
    d["segments"] = sorted(segs, key=lambda s: s.get("frames", [0])[0])
    # segments whose motion the images do not show (image_agreement.py) follow their segments
    if "image_disagreement" in d_old or "image_disagreement" in d_new:
        far = [x for x in d_old.get("image_disagreement") or []
               if isinstance(x, dict) and not (a <= x.get("frames", [0, 0])[0] and x.get("frames", [0, 0])[1] <= b)]
        far += list(d_new.get("image_disagreement") or [])
        d["image_disagreement"] = sorted(far, key=lambda x: x.get("frames", [0])[0])
    for key in ("root_residual_force_N_max", "root_residual_torque_Nm_max",
                "velocity_jump_at_keyframes_max", "root_velocity_jump_at_keyframes_max",
                "ground_penetration_mm_max",
                "flight_com_acceleration_error_max", "resimulation_qdd_defect_max",
                "resimulation_drift_mm_max"):
        vals = [v for v in (d_old.get(key), d_new.get(key)) if isinstance(v, (int, float))]
        if vals:
            d[key] = float(max(vals))   # an upper bound: the old value covers replaced frames too
    # per-segment drifts follow their segments; force spikes their frames
    drift = {}
    for dd in (d_old, d_new):
        for sd, v in zip(dd.get("segments") or [], dd.get("resimulation_drift_mm_per_segment") or []):
            if isinstance(sd, dict) and isinstance(sd.get("frames"), list):
                drift[tuple(sd["frames"])] = v
    if drift:
        d["resimulation_drift_mm_per_segment"] = [drift.get(tuple(sd.get("frames", ())))
                                                  for sd in d["segments"]]
    replaced = {int(f) for f in frames[rep]}
    spikes = sorted([int(f) for f in d_old.get("contact_force_spike_frames") or [] if int(f) not in replaced]
                    + [int(f) for f in d_new.get("contact_force_spike_frames") or [] if int(f) in replaced])
    if "contact_force_spike_frames" in d_old or "contact_force_spike_frames" in d_new:
        d["contact_force_spike_frames"] = spikes
        kept_old = any(int(f) not in replaced for f in d_old.get("contact_force_spike_frames") or [])
        bws = [v for v, keep in ((d_old.get("contact_force_spike_bw_max"), kept_old),
                                 (d_new.get("contact_force_spike_bw_max"), bool(d_new.get("contact_force_spike_frames"))))
               if keep and isinstance(v, (int, float))]
        d["contact_force_spike_bw_max"] = float(max(bws)) if bws else 0.0
    d["status"] = d_new.get("status", CONVERGED)
    d["message"] = d_new.get("message", "")
    d["warnings"] = list(d_new.get("warnings") or [])
    timings = dict(d_old.get("timings_s") or {})
    timings["resolve"] = round(float(seconds), 3)
    for k, v in (d_new.get("timings_s") or {}).items():
        if k in ("keys", "build", "solve", "resimulation") and isinstance(v, (int, float)):
            timings[f"resolve_{k}"] = v
    d["timings_s"] = timings
    d["resolved_frames"] = [int(a), int(b)]
    d["resolve_iterations"] = [int(s.get("iterations", 0)) for s in (d_new.get("segments") or [])]
    return ActorResult(
        name=prev.name, frames=np.array(prev.frames, copy=True),
        joints_world=put(prev.joints_world, part.joints_world),
        root_position=put(prev.root_position, part.root_position),
        root_quaternion_wxyz=put(prev.root_quaternion_wxyz, quat_new),
        mass_kg=prev.mass_kg, bone_lengths_m=dict(prev.bone_lengths_m),
        dof_names=list(prev.dof_names), dof_values=dofs,
        torque_names=list(prev.torque_names), torque_values=torques,
        contact_forces=contacts, diagnostics=d, extra=dict(prev.extra))
