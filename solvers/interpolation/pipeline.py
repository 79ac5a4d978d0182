"""The interpolation stage: :func:`interpolate` (``stages.STAGES["interpolation"]``).

For every actor: build the problem (``problem``), solve its segments
(``solve``), check the solution (contacts the images contradict, a poor fit),
re-simulate it (``resimulate``) and write the result: dofs, joints, root pose,
joint torques, contact forces and diagnostics.

A result is returned as success (``diagnostics["status"] == "converged"``)
only when every segment converged and every check passed; otherwise the
status names what went wrong and the message says what to change.  Statuses:

``converged``           all good;
``not_converged``       IPOPT stopped without meeting the constraints;
``infeasible``          no motion meets the contacts and physics together;
``contact_off_floor``   a ground contact whose foot a key pose or the images
                        put far above the floor;
``contact_moves``       key poses disagree on a stationary contact's place;
``flight_too_long``     no contact for longer than a jump can last;
``poor_fit``            the motion obeys physics but reprojects far from the
                        observations.

The motion of a failed actor is still written (the best available: the
segments' solutions, or the linear interpolation of the key poses) so a
caller can show it, but the command line writes nothing for it.
"""

import time
from dataclasses import replace

import numpy as np
from scipy.spatial.transform import Rotation

from .. import names
from ..blas_threads import single_blas_thread
from ..formats import ActorResult, Camera, ContactForce, Result
from ..formats.result import CONVERGED
from ..skeleton import ACTUATED_DOF_NAMES, DOF_INDEX, DOF_NAMES, forward_kinematics
from ..skeleton import rotations as rot
from ..skeleton.kinematics import root_rotation
from . import framemodel
from .force_spikes import force_spikes
from .image_agreement import disagreements
from .turns import choose_turns
from .weight_balance import WEIGHT_BALANCE_TOL, balance_diagnostics
from .problem import SOURCES, ProblemError, Settings, build_problem
from .reference import linear_interpolation
from .resimulate import resimulate
from .init import solve_with_start
from .refit import solve_refit
from .solve import segment_fixed_points, solve_segments, velocity_jumps, velocity_pass

__all__ = ["interpolate", "interpolate_actor"]

_P = names.POINT_INDEX
G = 9.81
ROOT_TRANSLATION = tuple(DOF_INDEX[d] for d in ("root.tx", "root.ty", "root.tz"))


def interpolate(capture, keyframe_result, log, settings=None, physics=True, warm_start=None,
                frames=None, refit_keys=()):
    """Physically based motion between the key poses of every actor (paper §5.2).

    Parameters
    ----------
    capture : Capture
    keyframe_result : Result or None
        The keyframe stage's result: key poses (dofs), bone lengths, camera.
        Ignored (may be None) with ``warm_start``.
    log : Log
    settings : Settings, optional
    physics : bool
        False: image + smoothness alone (no root rows, no forces), the
        paper's "without physics" comparison.
    warm_start : Result, optional
        A previous interpolation result (refinement, paper §5.3): only the
        segments overlapping ``frames`` are re-solved, from that motion, with
        its bone lengths, sole heights, camera and key poses held (a keyframe
        it lacks, or one in ``refit_keys``, is fitted alone with the lengths
        fixed); every other frame is returned unchanged.  See
        :mod:`.resolve`.
    frames : (int, int), optional
        ``(lo, hi)`` clip frames to re-solve (with ``warm_start``; default:
        every frame).
    refit_keys : iterable of int
        Keyframes whose pose is re-fitted to their observations (a keyframe
        the user corrected), with ``warm_start``.

    Returns
    -------
    Result
        Frames from each actor's first to last keyframe; the camera of the
        keyframe result.  Check ``diagnostics["status"]`` of every actor.

    Raises
    ------
    SolveError
        The keyframe result lacks what the interpolation needs.
    resolve.ResolveInputError
        (``ValueError``, with ``warm_start``) ``frames`` outside the
        keyframes, or a previous result that cannot seed them; its ``field``
        says which.
    Cancelled
        The user cancelled.
    """
    from ..formats import Capture
    if warm_start is not None:
        from .resolve import resolve
        if frames is None:
            keys = [k for a in capture.actors for k in a.keyframes]
            frames = (min(keys), max(keys)) if keys else (0, 0)
        # a re-solve holds the previous motion at the keyframes and solves only the
        # segments around the correction: key poses as constraints (the soft program is
        # one over the whole clip)
        settings = replace(settings or Settings(), key_poses="hard")
        return resolve(capture, warm_start, frames, log, settings, physics, refit_keys)
    if frames is not None or tuple(refit_keys):
        raise ValueError("frames, refit_keys: only with warm_start (a previous result)")
    if not isinstance(capture, Capture):
        raise TypeError("capture: expected a solvers.formats.Capture")
    if not isinstance(keyframe_result, Result):
        raise TypeError("keyframe_result: expected a solvers.formats.Result")
    settings = (settings or Settings()).validate()
    actors = []
    n = len(capture.actors)
    for k, actor in enumerate(capture.actors):
        sub = log.sub(k / n, (k + 1) / n)
        actors.append(interpolate_actor(capture, keyframe_result, actor.name, sub, settings, physics))
    return Result(_result_camera(keyframe_result.camera, actors), actors)


def _result_camera(camera, actors):
    """The keyframe result's camera, with a pose at every frame of a moving camera."""
    cams = [a.extra.pop("_cameras", None) for a in actors]
    if camera.extrinsics is None or camera.is_static:
        return camera
    extr = dict(camera.extrinsics)
    for c in cams:
        for f, (R, t) in (c or {}).items():
            extr.setdefault(f, (R, t))
    return Camera(camera.focal_px, camera.principal_px, extr, camera.focal_px_per_frame, extra=camera.extra)


def interpolate_actor(capture, keyframe_result, name, log, settings=None, physics=True):
    """Interpolate one actor; see :func:`interpolate`.  Returns an :class:`ActorResult`."""
    t0 = time.perf_counter()
    settings = settings or Settings()
    try:
        prob = build_problem(capture, keyframe_result, name, settings)
    except ProblemError as e:
        log.error(f"actor {name!r}: {e}")
        return _failed_from_keys(capture, keyframe_result, name, e.status, str(e), time.perf_counter() - t0)
    for w in prob.warnings:
        log.warning(f"actor {name!r}: {w}")
    # which way round the body turns between keyframes: the frames between decide (turns.py)
    key_q, flipped = choose_turns(prob)
    prob = replace(prob, key_q=key_q)
    for a, b, e_near, e_kept in flipped:
        log.info(f"actor {name!r}: frames {a}..{b}: the body turns the long way round (the tracked frames "
                 f"reproject {e_kept:.1f} px that way against {e_near:.1f} px the short way)")
    t_build = time.perf_counter() - t0
    if settings.force_rate_weight is None and prob.settings.force_rate_weight > 0:
        log.info(f"actor {name!r} never leaves the ground: its contact forces are kept from jumping "
                 f"between frames, as a walker's do (force rate {prob.settings.force_rate_weight:g})")
    if settings.shoulder_torque_factor is None and prob.settings.shoulder_torque_factor != 1.0:
        log.info(f"actor {name!r} stays on the ground: its arms swing from the shoulders as a "
                 f"walker's do, with little torque (shoulder torque factor "
                 f"{prob.settings.shoulder_torque_factor:g})")
    if settings.force_weight is None and prob.flights:
        log.info(f"actor {name!r} leaves the ground: its contact forces are spread over each stance "
                 f"rather than taken in one frame by a straight leg (force weight "
                 f"{prob.settings.force_weight:g})")
    unknown = [ph for ph in prob.ground if ph.target is None]
    if unknown:
        log.info(f"actor {name!r}: {len(unknown)} ground contact phase(s) have no keyframe; their "
                 "places are estimated from the images")
    n_messages = len(log.messages)
    if prob.settings.key_poses == "refit":
        prob, solutions = solve_refit(prob, capture.actor(name), log.sub(0.0, 0.85), physics)
    else:
        solutions = solve_with_start(prob, log.sub(0.0, 0.85), physics, solve=solve_segments)
    solutions, velocity_pass_record = _velocity_continuity(prob, solutions, physics, log.sub(0.85, 0.9), name)
    t_solve = time.perf_counter() - t0 - t_build
    log.progress(0.92, "re-simulating")
    # one BLAS thread: on the shared two-core machine multithreaded OpenBLAS took
    # 0.35-9.6 s here for a 100-frame clip, against 0.15-0.21 s on one thread
    with single_blas_thread():
        report = resimulate(prob, solutions)
    t_resim = time.perf_counter() - t0 - t_build - t_solve
    result = _assemble(prob, solutions, report, keyframe_result.actor(name),
                       {"build": t_build, "solve": t_solve, "resimulation": t_resim})
    result.diagnostics["timings_s"]["interpolation"] = round(time.perf_counter() - t0, 3)
    if velocity_pass_record is not None:
        result.diagnostics["velocity_pass"] = velocity_pass_record
    spikes = result.diagnostics["contact_force_spike_frames"]
    if spikes:
        shown = ", ".join(str(f) for f in spikes[:6]) + (", ..." if len(spikes) > 6 else "")
        smooth = ("raise the force rate" if prob.settings.force_rate_weight else
                  "solve with Key Poses > Refitted, Smooth Forces (command line: --force-rate 15)")
        log.warning(f"actor {name!r}: the vertical contact force jumps to up to "
                    f"{result.diagnostics['contact_force_spike_bw_max']:.1f} body weights in single frames "
                    f"({shown}), next to contact changes: those frames' forces and torques are not "
                    f"estimates to rely on; for smooth forces {smooth}")
    for far in result.diagnostics["image_disagreement"]:
        log.warning(_disagreement_message(name, far, prob.settings.noise_px))
    carried, needed = (result.diagnostics[k] for k in ("contact_force_weight_carried",
                                                       "contact_force_weight_needed"))
    if physics and carried is not None and abs(carried - needed) > WEIGHT_BALANCE_TOL:
        where = ", ".join(map(str, result.diagnostics["contact_force_weight_unexplained_keyframes"]))
        if velocity_pass_record is None:
            fix = ("solving with the velocity continuous at the keyframes (command line: --continuity "
                   "velocity) may mend it")
        else:
            fix = (f"solved again with the velocity continuous at the keyframes "
                   f"({velocity_pass_record['segments_converged']} of {len(solutions)} segments converged), "
                   "it still misses")
        log.warning(f"actor {name!r}: over the clip the contact forces carry {100 * carried:.0f} % of the "
                    f"body weight where the motion needs {100 * needed:.0f} %: the rest is the motion's "
                    f"vertical velocity jumping at keyframes ({where or 'none inside'}), which no force "
                    "explains. The motion is a fit; its contact forces and joint torques are not "
                    f"estimates to rely on. Keyframes inside the stance phases of a run give this; {fix} "
                    "(see the user guide, \"Forces of a run\")")
    for why in sorted({w for w in map(framemodel.frame_warning, segment_fixed_points(prob)) if w}):
        log.warning(f"the physics ran about 1.3x slower than it can: {why}")
    result.diagnostics["warnings"] = list(prob.warnings) + [
        t for lv, t in log.messages[n_messages:] if lv == "WARNING"]
    d = result.diagnostics
    if d["status"] == CONVERGED:
        log.info(f"actor {name!r}: {len(prob.frames)} frames in {len(solutions)} segments, reprojection "
                 f"{d['reprojection_px_mean']:.2f} px, root residual {d['root_residual_force_N_max']:.3g} N")
    else:
        log.error(f"actor {name!r}: {d['status']}: {d['message']}")
    return result


# ---------------------------------------------------------------------------

def _disagreement_message(name, far, noise_px):
    """The warning for one ``image_agreement.disagreements`` item."""
    a, b = far["stretch"]
    head = (f"actor {name!r}: frames {a}..{b}: the motion misses the images: over frames "
            f"{far['frames'][0]}..{far['frames'][1]} a quarter of the points lie "
            f"{far['reprojection_px_p75']:.1f} px or more from where the images put them (about "
            f"{noise_px:g} px expected). Physics and the images disagree there, and the motion there is "
            "not a reconstruction to rely on. ")
    if far["airborne"] is None:
        return head + ("Check the contacts there (one missing, or marked longer than the foot stays down) "
                       "and the tracks, or add a keyframe inside")
    c, d = far["airborne"]
    return head + (f"Frames {c}..{d} have no contact marked, so they are solved as a flight: if hands, knees "
                   "or the body rest on the floor or a support there, mark those contacts (a fixed contact "
                   "for a hand on a support); if the actor is in the air, check the tracks there or add a "
                   "keyframe inside")


def _weight_carried(prob, solutions):
    """Body weight the solutions' contact forces carry over the clip, and what their
    motion needs (``weight_balance``; body weights): the result's own figures."""
    q = _stitch(prob, solutions, "q")
    d = balance_diagnostics(prob.frames, q, prob.lengths, prob.params, prob.mass_kg, prob.dt,
                            prob.key_frames, _contact_forces(prob, solutions, forward_kinematics(q, prob.lengths)), G)
    return d["contact_force_weight_carried"], d["contact_force_weight_needed"]


def _velocity_continuity(prob, solutions, physics, log, name):
    """The solutions, made continuous in velocity at the keyframes where that is asked
    for (``Settings.continuity`` "velocity": after every path, whose re-solves free the
    ends again) or, with "auto", where their forces do not carry the body's weight.

    The second is the run of ``weight_balance.py``: segments meeting at mid-stance
    keyframes in position only let the body sink towards them.  Solved again with the
    root's translational velocity held at the two neighbours' mean, the forces carry it
    (measured on the Rajagopal run, seeds 0-2: 64 / 57 / 67 % of the body weight -> 94 /
    92 / 92 %, where the motion needs 97 / 97 / 100 %); the pass is kept when the forces
    then carry more of the weight (a segment whose pass failed keeps its first solution).

    Returns
    -------
    solutions : list of SegmentSolution
    record : dict or None
        ``diagnostics["velocity_pass"]``: why it ran, which velocities were held, the
        weight gap before and after (body weights), how many segments converged, whether it
        was kept; None when it did not run.
    """
    n = prob.n_segments
    if (not physics or prob.settings.continuity == "position" or n < 2 or len(solutions) != n
            or any(s.status != CONVERGED for s in solutions)):
        return solutions, None
    asked = prob.settings.continuity == "velocity"
    carried, needed = _weight_carried(prob, solutions)
    before = carried - needed
    if asked:
        if max(velocity_jumps(prob, solutions), default=0.0) < 1e-6:
            return solutions, None
    elif abs(before) <= WEIGHT_BALANCE_TOL:
        return solutions, None
    if not asked:
        log.info(f"actor {name!r}: the contact forces carry {100 * carried:.0f} % of the body weight where "
                 f"the motion needs {100 * needed:.0f} %; solving the segments again with the velocity "
                 "continuous at the keyframes")
    # for the weight, the root's translation first: held in all 37 dofs the run's 3D error
    # rose 0.4-1.0 cm (seeds 0-2: 8.4 / 11.6 / 10.5 -> 8.9 / 12.0 / 11.5), in these 3 it did
    # not (8.3 / 11.5 / 10.4), and the forces carried the weight as well; all 37 next only
    # where that leaves the gap above the tolerance (the joints' velocities move the centre
    # of mass too: with Smooth Forces the root alone left -0.15 to -0.18)
    best, best_gap, best_weight, held, converged = solutions, before, (carried, needed), None, 0
    for dofs in ((None,) if asked else (ROOT_TRANSLATION, None)):
        if dofs is None and not asked and abs(best_gap) <= WEIGHT_BALANCE_TOL:
            break
        start = best
        passed = velocity_pass(prob, start, physics, log, dofs=dofs)
        carried, needed = _weight_carried(prob, passed)
        gap = carried - needed
        # a segment whose pass failed keeps the solution it started from (velocity_pass):
        # every segment kept is a converged one; the pass is kept where the forces carry
        # more of the weight (measured on the Rajagopal run, seeds 1 / 2 with all 37 dofs: 5
        # of 6 segments converged, the gap -0.40 -> -0.11 and -0.33 -> -0.04)
        if asked or abs(gap) < abs(best_gap):
            best, best_gap, best_weight = passed, gap, (carried, needed)
            held = "all" if dofs is None else "root translation"
            converged = int(sum(a is not b for a, b in zip(start, passed)))
    kept = held is not None
    record = {"reason": "continuity" if asked else "weight", "kept": kept, "held": held,
              "weight_gap_before": round(float(before), 4), "weight_gap_after": round(float(best_gap), 4),
              "segments_converged": converged}
    if not asked:
        carried, needed = best_weight
        if kept:
            log.info(f"actor {name!r}: with the velocity continuous ({held}) the forces carry "
                     f"{100 * carried:.0f} % of the body weight where the motion needs {100 * needed:.0f} %")
        else:
            log.info(f"actor {name!r}: the velocity-continuous pass did not help; the first motion is kept")
    return best, record


def _stitch(prob, solutions, attr):
    """Per-frame arrays of all segments (a keyframe belongs to the segment it starts)."""
    parts = [getattr(s, attr)[:-1] for s in solutions[:-1]] + [getattr(solutions[-1], attr)]
    return np.concatenate(parts, axis=0)


def _quaternions(q):
    R = root_rotation(rot.NUMPY, [q[:, i] for i in range(q.shape[1])])
    quat = Rotation.from_matrix(R).as_quat()[:, [3, 0, 1, 2]]
    # one hemisphere along the motion (no sign flips between frames)
    for i in range(1, len(quat)):
        if quat[i] @ quat[i - 1] < 0:
            quat[i] = -quat[i]
    return quat


def _reprojection(prob, X):
    """Mean pixel error per frame over the observations (weights > 0), and overall."""
    F = len(X)
    err = np.full(F, np.nan)
    all_e = []
    per_point = np.full((F, len(names.POINTS)), np.nan)
    for i in range(F):
        Xc = X[i] @ prob.cam_R[i].T + prob.cam_t[i]
        uv = prob.cam_f[i] * Xc[:, :2] / Xc[:, 2:3] + prob.cam_c[i]
        e_all = []
        for s in range(len(SOURCES)):
            m = prob.w[i, s] > 0
            if m.any():
                e = np.linalg.norm(uv[m] - prob.uv[i, s, m], axis=1)
                e_all.append(e)
                per_point[i, m] = e
        if e_all:
            e = np.concatenate(e_all)
            err[i] = float(e.mean())
            all_e.append(e)
    mean = float(np.concatenate(all_e).mean()) if all_e else float("nan")
    return mean, err, per_point


def _apparent_height(prob, i, p_world, uv):
    """Height (m) of the point on the vertical through ``p_world`` that projects nearest ``uv``."""
    zs = np.linspace(-0.3, 1.5, 181)
    P = np.repeat(p_world[None], len(zs), axis=0)
    P[:, 2] = zs
    Xc = P @ prob.cam_R[i].T + prob.cam_t[i]
    proj = prob.cam_f[i] * Xc[:, :2] / np.maximum(Xc[:, 2:3], 1e-6) + prob.cam_c[i]
    e = np.linalg.norm(proj - uv, axis=1)
    k = int(np.argmin(e))
    return float(zs[k]), float(e[k])


def _contact_checks(prob, X, per_point_err):
    """The images put a ground-contact foot far above the floor: (frame, point, height) or None."""
    s = prob.settings
    worst = None
    rolls = prob.toe_roll()
    for ph in prob.ground:
        h = prob.sole_height(ph.point)
        j = _P[ph.point]
        for f in range(ph.start, ph.end + 1):
            if f in rolls.get(ph.point, ()):
                continue                  # the ball rises there, rolling about its toe tip
            i = prob.index(f)
            if not (per_point_err[i, j] > 3.0 * s.noise_px + 5.0):
                continue
            for sl in range(len(SOURCES)):
                if prob.w[i, sl, j] > 0:
                    z, e = _apparent_height(prob, i, X[i, j], prob.uv[i, sl, j])
                    above = z - h
                    if above > s.max_contact_height_m and e < per_point_err[i, j] and \
                            (worst is None or above > worst[2]):
                        worst = (f, ph, above)
    return worst


def _contact_forces(prob, solutions, X):
    """Result contact forces: heels at their sole points, balls (with their toe tips) at the
    centre of pressure, fixed contacts at their points."""
    frames = prob.frames
    F = len(frames)
    forces = _stitch(prob, solutions, "forces")                # (F, 6, 3)
    out = []
    tips = {toe: framemodel.APPLY_POINTS.index(tip) for tip, toe in framemodel.TIP_OF.items()}
    for k, point in enumerate(names.FOOT_CONTACT_POINTS):
        active = np.zeros(F, bool)
        for ph in prob.ground:
            if ph.point == point:
                active[prob.index(ph.start):prob.index(ph.end) + 1] = True
        if not active.any():
            continue
        h = prob.sole_height(point)
        j = _P[point]
        pos = X[:, j].copy()
        pos[:, 2] -= h
        f = forces[:, k].copy()
        if point in tips:
            side = point[-2:]
            tip_pos = framemodel.tip_position(X[:, j], X[:, _P["ankle" + side]], prob.lengths, side,
                                              prob.sole["toe"], prob.toe_rest(), prob.tip_fraction)
            f_tip = forces[:, tips[point]]
            total = f + f_tip
            wsum = np.maximum(f[:, 2], 0) + np.maximum(f_tip[:, 2], 0)
            a = np.where(wsum > 1e-9, np.maximum(f_tip[:, 2], 0) / np.maximum(wsum, 1e-9), 0.0)
            pos = pos + a[:, None] * (tip_pos - pos)
            f = total
        out.append(ContactForce(point, frames[active], pos[active], f[active]))
    fixed = {}
    for s in solutions:
        for p, arr in s.fixed_forces.items():
            fixed.setdefault(p, np.zeros((F, 3)))
    if fixed:
        for si, s in enumerate(solutions):
            a = prob.index(s.frames[0])
            rows = slice(a, a + len(s.frames) - (1 if si < len(solutions) - 1 else 0))
            for p, arr in s.fixed_forces.items():
                fixed[p][rows] = arr[:rows.stop - rows.start]
        for p, arr in fixed.items():
            active = np.zeros(F, bool)
            for ph in prob.fixed:
                if ph.point == p:
                    active[prob.index(ph.start):prob.index(ph.end) + 1] = True
            out.append(ContactForce(p, frames[active], X[active, _P[p]], arr[active]))
    return out


def _slide_and_penetration(prob, X):
    slides, pen = [], 0.0
    rolls = prob.toe_roll()
    for ph in prob.ground:
        j = _P[ph.point]
        frames = np.arange(ph.start, ph.end + 1)
        roll = np.isin(frames, sorted(rolls.get(ph.point, ())))
        seg = X[prob.index(ph.start):prob.index(ph.end) + 1, j]
        # soft key poses: the place is solved, the key poses' is only where it started
        held = ph.target is not None and prob.settings.key_poses != "soft"
        ref = ph.target if held else seg[~roll].mean(axis=0)
        slides.extend(np.linalg.norm(seg[~roll, :2] - np.asarray(ref)[:2], axis=1).tolist())
        if roll.any():
            slides.extend(_tip_slide(prob, X, ph.point, frames[roll]).tolist())
    for point in names.FOOT_CONTACT_POINTS:
        z = X[:, _P[point], 2] - prob.sole_height(point)
        pen = max(pen, float(np.max(-z)))
    return (float(np.mean(slides)) * 1000.0 if slides else 0.0), max(pen, 0.0) * 1000.0


def _tip_slide(prob, X, point, frames):
    """How far (m) the toe tip a ball rolls about (``problem.toe_roll_frames``) is from its
    mean place on the floor over ``frames``: while the ball rolls, the tip is the contact."""
    side = point[-2:]
    i = np.array([prob.index(f) for f in frames])
    tip = framemodel.tip_position(X[i, _P[point]], X[i, _P["ankle" + side]], prob.lengths, side,
                                  prob.sole["toe"], prob.toe_rest(), prob.tip_fraction)
    return np.linalg.norm(tip[:, :2] - tip[:, :2].mean(axis=0), axis=1)


def _flight_com_error(prob, q):
    """Largest |centre-of-mass acceleration - g| in flight (m/s^2), or None without flight.

    Central differences of the CoM at frames whose two neighbours are airborne too
    (a difference straddling a take-off or landing frame measures the push, not
    the flight)."""
    from .. import dynamics
    if not prob.flights:
        return None
    c = dynamics.com_position(q, prob.lengths, prob.params)
    worst = None
    for a, b in prob.flights:
        for f in range(a + 1, b):
            i = prob.index(f)
            if 1 <= i < len(c) - 1:
                acc = (c[i + 1] - 2 * c[i] + c[i - 1]) / prob.dt ** 2
                e = float(np.linalg.norm(acc - [0.0, 0.0, -G]))
                worst = e if worst is None else max(worst, e)
    return worst


def _assemble(prob, solutions, report, key_actor, timings):
    from .. import dynamics
    s = prob.settings
    q = _stitch(prob, solutions, "q")
    u = _stitch(prob, solutions, "u")
    root = _stitch(prob, solutions, "root")
    X = forward_kinematics(q, prob.lengths)
    mean_px, per_frame, per_point = _reprojection(prob, X)
    f_res, n_res = dynamics.root_wrench(q, root * prob.mass_kg * G)
    slide_mm, pen_mm = _slide_and_penetration(prob, X)
    seg_diags = []
    for sol in solutions:
        a = prob.index(sol.frames[0])
        b = a + len(sol.frames)
        seg_px = float(np.nanmean(per_frame[a:b])) if np.any(np.isfinite(per_frame[a:b])) else 0.0
        seg_diags.append({"frames": [int(sol.frames[0]), int(sol.frames[-1])], "status": sol.status,
                          "message": sol.message, "iterations": int(sol.iterations),
                          "seconds": round(float(sol.seconds), 3), "ipopt_status": sol.ipopt_status,
                          "reprojection_px_mean": round(seg_px, 3),
                          "root_violation": float(sol.stats["root_violation"]),
                          "contact_violation_m": float(sol.stats["contact_violation_m"]),
                          # decided per actor when not given (Settings.for_flights)
                          "force_rate_weight": float(s.force_rate_weight),
                          "force_weight": float(s.force_weight),
                          "shoulder_torque_factor": float(s.shoulder_torque_factor)})
        if "accel_weight" in sol.stats:   # loosened or relaxed: the weight it was solved with
            seg_diags[-1]["accel_weight"] = float(sol.stats["accel_weight"])
        if "loosened" in sol.stats:       # the try, kept or not
            seg_diags[-1]["loosened"] = sol.stats["loosened"]
        if "relaxed" in sol.stats:      # the lighter pull on the swing (relax.py), kept or not
            seg_diags[-1]["relaxed"] = sol.stats["relaxed"]
        if "refit" in sol.stats:        # its first pass, and how far its start's key pose moved
            seg_diags[-1]["refit"] = sol.stats["refit"]
        if "start" in sol.stats:        # solved again from the images' start ("auto"), kept or not
            seg_diags[-1]["start"] = sol.stats["start"]
    status, message = CONVERGED, ""
    bad = [d for d in seg_diags if d["status"] != CONVERGED]
    if bad:
        status = bad[0]["status"]
        message = "; ".join(d["message"] for d in bad if d["message"])
        if len(bad) > 1:
            message = f"{len(bad)} of {len(seg_diags)} segments failed: " + message
    else:
        worst = _contact_checks(prob, X, per_point)
        poor = [d for d in seg_diags if d["reprojection_px_mean"] > s.max_reprojection_px]
        if worst is not None:
            f, ph, above = worst
            status = "contact_off_floor"
            message = (f"ground contact {ph.point} frames {ph.start}..{ph.end}: at frame {f} the image puts "
                       f"{ph.point} {above * 100:.0f} cm above the floor; end the contact earlier or "
                       f"check the annotation of {ph.point} there")
        elif poor:
            d = poor[0]
            status = "poor_fit"
            message = (f"frames {d['frames'][0]}..{d['frames'][1]}: the physically valid motion reprojects "
                       f"{d['reprojection_px_mean']:.1f} px from the observations (more than "
                       f"{s.max_reprojection_px:g}); check the contacts there (a missed or extra contact, "
                       "a flight too long) or add a keyframe inside")
    jumps = velocity_jumps(prob, solutions)
    spikes, spike_bw = _force_spikes(prob, solutions)
    contacts = _contact_forces(prob, solutions, X)
    diagnostics = {
        "reprojection_px_mean": mean_px,
        "reprojection_px_per_frame": [None if not np.isfinite(v) else round(float(v), 4) for v in per_frame],
        "root_residual_force_N_max": float(np.max(np.linalg.norm(f_res, axis=1))),
        "root_residual_torque_Nm_max": float(np.max(np.linalg.norm(n_res, axis=1))),
        "contact_slide_mm_mean": slide_mm,
        "ground_penetration_mm_max": pen_mm,
        "flight_com_acceleration_error_max": _flight_com_error(prob, q),
        "velocity_jump_at_keyframes_max": max(jumps, default=0.0),
        # the root's translation alone (m/s): what a velocity pass for the weight holds
        "root_velocity_jump_at_keyframes_max": max(velocity_jumps(prob, solutions, ROOT_TRANSLATION),
                                                   default=0.0),
        "contact_force_spike_frames": spikes,
        "contact_force_spike_bw_max": spike_bw,
        # segments whose motion the images do not show (image_agreement.py): a missed contact
        "image_disagreement": disagreements(per_point, prob.frames, [d["frames"] for d in seg_diags],
                                            prob.touching(), s.noise_px),
        # the body weight the forces carry over the clip, against what its motion needs
        # (weight_balance.py): apart where velocity jumps at keyframes stand in for a push
        **balance_diagnostics(prob.frames, q, prob.lengths, prob.params, prob.mass_kg, prob.dt,
                              prob.key_frames, contacts, G),
        "status": status,
        "message": message,
        "segments": seg_diags,
        "dynamics": "solvers.dynamics (de Leva inertias, recursive Newton-Euler)",
        # compiled with the extension, or casadi's virtual machine and why (about 1.3x slower)
        "frame_functions": "; ".join(sorted({framemodel.frame_mode(p) for p in segment_fixed_points(prob)})),
        "timings_s": dict(_key_timings(key_actor), **{k: round(v, 3) for k, v in timings.items()}),
    }
    diagnostics.update(report.as_dict())
    quat = _quaternions(q)
    extra = {"sole_heights_m": dict(prob.sole)}
    if key_actor is not None:
        extra.update({k: v for k, v in key_actor.extra.items() if k not in extra})
    extra["_cameras"] = {int(f): (prob.cam_R[i], prob.cam_t[i]) for i, f in enumerate(prob.frames)}
    return ActorResult(prob.name, prob.frames, X, q[:, :3], quat, prob.mass_kg,
                       {b: float(l) for b, l in zip(names.BONES, prob.lengths)},
                       list(DOF_NAMES), q, list(ACTUATED_DOF_NAMES), u,
                       contacts, diagnostics, extra)


def _force_spikes(prob, solutions):
    """Frames (numbers) of one-frame vertical force spikes and the largest, in body weights."""
    forces = _stitch(prob, solutions, "forces")                # (F, 6, 3) N
    vertical = forces[:, :, 2].sum(axis=1) / (prob.mass_kg * G)
    idx = force_spikes(vertical, prob.touching())
    return [int(prob.frames[i]) for i in idx], round(float(max((vertical[i] for i in idx), default=0.0)), 2)


def _key_timings(key_actor):
    t = key_actor.diagnostics.get("timings_s") if key_actor is not None else None
    return dict(t) if isinstance(t, dict) else {}


def _failed_from_keys(capture, keyframe_result, name, status, message, seconds):
    """An actor result for a problem that could not be solved: the key poses linearly
    interpolated, no forces, the status and message."""
    actor = capture.actor(name)
    kr = keyframe_result.actor(name)
    keys = np.array(actor.keyframes)
    cols = [kr.dof_names.index(d) for d in DOF_NAMES]
    frames_kr = [int(f) for f in kr.frames]
    key_q = np.array([kr.dof_values[frames_kr.index(k), cols] for k in keys], float)
    frames = np.arange(keys[0], keys[-1] + 1)
    q = linear_interpolation(keys, key_q, frames)
    L = np.array([kr.bone_lengths_m[b] for b in names.BONES])
    X = forward_kinematics(q, L)
    diagnostics = {"status": status, "message": message,
                   "timings_s": dict(_key_timings(kr), interpolation=round(seconds, 3))}
    return ActorResult(name, frames, X, q[:, :3], _quaternions(q), actor.mass_kg,
                       dict(kr.bone_lengths_m), list(DOF_NAMES), q, list(ACTUATED_DOF_NAMES),
                       np.zeros((len(frames), len(ACTUATED_DOF_NAMES))), [], diagnostics,
                       {k: v for k, v in kr.extra.items()})

