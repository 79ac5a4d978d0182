"""A starting motion for the segment programs: per-frame fits propagated from the keyframes.

The linear interpolation of two key poses misses every motion that returns to
the pose it left (a stride of a run between two keyframes a stride apart:
the legs never swing), and IPOPT started there ends in a local optimum far
from the images (the run of table 1: 6.3 px for 2 px tracks, 15 cm).  This
module builds a start that follows the images instead:

1. **Passes.**  Between every two consecutive keyframes ``a < b`` a forward
   pass fits frame ``a + 1, a + 2, ...`` one after the other, each starting
   from (and pulled towards) the previous frame's fit extrapolated with its
   velocity, and a backward pass fits ``b - 1, b - 2, ...`` from the other key
   pose.  Each fit is a small least-squares problem over the 37 dofs: the
   frame's 2D observations (robust, as the interpolation weighs them), the
   bone lengths and camera fixed, the pull to the prediction, the contact
   points held where they were (a ground contact whose place no keyframe
   fixes is held where the pass first met it, z at the sole height), the
   soles above the floor, and the joint limits as bounds.  The pull to the
   previous frame chooses between the limb depth ambiguities by continuity.
2. **Blend.**  The two passes are blended with a cosine weight (the forward
   pass near ``a``, the backward one near ``b``), so the motion meets both
   key poses.
3. **Refit.**  Every interior frame is fitted once more from the blend,
   pulled to it, with the contact places now the mean of the blend over
   each phase: where the passes disagreed the blend is between two fits, and
   the refit puts it back on the images.

All fits of a step are one batch (``solvers.keyframes.fit.fk_with_jacobian``
mapped over the batch, a damped Gauss-Newton step per element, clipped into
the bounds): the passes of every segment advance together, and the refit
is one batch of all interior frames.

A better start is not always a better solution (on a CMU segment the program
itself prefers the posture the propagated start leads to, and it is wrong), so
:func:`solve_with_start` (the stage's entry, ``DEFAULT_START = "auto"``) solves
from the linear start first and again from this one only the segments whose
solution reprojects far above the pixel noise or did not converge, keeping the
converged solution with the lower objective.

Entry points: :func:`solve_with_start` (``pipeline.interpolate_actor``);
:func:`propagated_motion` (``prob``) -> poses ``(F, 37)`` for
``solve.solve_segments(q_init=...)``.
"""

import numpy as np

from .. import names
from ..blas_threads import single_blas_thread
from ..skeleton import DOF_LOWER, DOF_UPPER, N_DOFS

__all__ = ["solve_with_start", "solve_auto", "starting_motion", "propagated_motion", "DEFAULT_START"]

#: How ``pipeline.interpolate_actor`` starts the segment programs when
#: ``problem.Settings.start`` does not say (its default is the same):
#:
#: ``"auto"``        from the linear interpolation; a segment whose solution then
#:                   reprojects more than ``RESOLVE_PX_FACTOR`` times the pixel noise,
#:                   or that did not converge, is solved again from
#:                   :func:`propagated_motion`, and the converged solution with the
#:                   lower objective is kept;
#: ``"propagated"``  every segment from :func:`propagated_motion`;
#: ``"linear"``      the segment programs' own start only.
DEFAULT_START = "auto"
RESOLVE_PX_FACTOR = 2.0

_P = names.POINT_INDEX
_FOOT = np.array([_P[p] for p in names.FOOT_CONTACT_POINTS])
_N_POINTS = len(names.POINTS)

# pull to the prediction, per frame (one unit of cost = one noise-sized pixel error)
PULL_ROOT_M = 0.05          # root translation (m)
PULL_ANGLE_RAD = 0.1        # root and joint angles (rad)
PULL_REFIT = 2.0            # the refit's pull to the blend: this many times looser
DEPTH_M = 0.05              # the root's distance from the camera, pulled to the key poses' line
CONTACT_M = 0.002           # contact points held to 2 mm
FLOOR_M = 0.005             # soles below the floor: 5 mm per unit of cost
VELOCITY_SHARE = 0.5        # the prediction: previous fit + this share of its velocity
MAX_ITER = 4                # damped Gauss-Newton steps per fit
REFIT_ITER = 4
LINEAR_PRIOR_RAD = 0.5      # angles: the weak prior towards the key poses' interpolation
STEP_TOL = 1e-4             # a fit has converged when no dof moves more (rad or m)


def starting_motion(prob, start="propagated"):
    """The start to hand to ``solve.solve_segments(q_init=...)``.

    Parameters
    ----------
    prob : ActorProblem
    start : {"propagated", "linear"}

    Returns
    -------
    ndarray (F, 37) or None
        None: the segment programs' own start (the linear interpolation of the
        key poses) -- with ``"linear"``, and when the images do not count
        (``settings.image_weight == 0``, the "no image" comparison: a start
        fitted to the images would bring them in through the back door).

    Raises
    ------
    ValueError
        ``start`` is neither.
    """
    if start not in ("propagated", "linear"):
        raise ValueError(f"start: expected 'propagated' or 'linear', got {start!r}")
    if start == "linear" or not prob.settings.image_weight > 0 or len(prob.key_frames) < 2:
        return None
    q = propagated_motion(prob)
    # a start is only a start: never let a failed fit reach the solver
    return q if np.all(np.isfinite(q)) else None


def solve_with_start(prob, log, physics=True, start=None, solve=None):
    """``solve.solve_segments`` with the start ``start`` asks for (see ``DEFAULT_START``).

    Parameters
    ----------
    prob : ActorProblem
    log : Log
    physics : bool
    start : {"auto", "propagated", "linear"}, optional
        Default ``DEFAULT_START``.
    solve : callable, optional
        ``solve_segments`` (default ``solve.solve_segments``).

    Returns
    -------
    list of SegmentSolution
        As ``solve_segments``; a re-solved segment's ``stats["start"]`` says
        which start its solution came from and what the other one reached;
        over-smoothed segments are loosened (``discrepancy.loosen_over_smoothed``).
    """
    from .discrepancy import loosen_over_smoothed
    if solve is None:
        from .solve import solve_segments as solve
    if start is None:
        start = getattr(getattr(prob, "settings", None), "start", None) or DEFAULT_START
    if start not in ("auto", "propagated", "linear"):
        raise ValueError(f"start: expected 'auto', 'propagated' or 'linear', got {start!r}")
    if start != "auto":
        q0 = starting_motion(prob, start)
        solutions = solve(prob, log, physics=physics, q_init=q0)
        return loosen_over_smoothed(prob, solutions, log, physics)
    solutions = solve_auto(prob, log, physics, solve)
    return loosen_over_smoothed(prob, solutions, log, physics)


def solve_auto(prob, log, physics, solve, capped=False):
    """The ``"auto"`` start of :func:`solve_with_start`, without its loosening.

    ``capped``: the programs stop at an iteration cap by design (``refit``'s step 1),
    so a solution that stopped there counts as one that converged: a segment is
    solved again only where it reprojects poorly, and either start's solution may
    be kept.
    """
    from .relax import solve_relaxed
    from .transcription import STALL_ITERATIONS
    # a cycling solve is stopped early: it is solved again from the images' start below
    # (a capped program ends before the stall rule could: no watch)
    retry = prob.settings.image_weight > 0 and not capped
    solutions = solve(prob, log, physics=physics, stall_iterations=STALL_ITERATIONS if retry else None)
    limit = RESOLVE_PX_FACTOR * float(prob.settings.noise_px)
    done = ("converged", "not_converged") if capped else ("converged",)
    # converged far from the images (a wrong basin), or stopped short: try the other start
    poor = [k for k, sol in enumerate(solutions)
            if (sol.status == "not_converged" and not capped)
            or (sol.status in done and _reprojection_px(prob, sol) > limit)]
    if not poor or not prob.settings.image_weight > 0:
        return solutions
    q0 = starting_motion(prob, "propagated")
    if q0 is None:
        return solutions
    where = {prob.segment_frames(i): i for i in range(prob.n_segments)}
    for k in poor:
        log.check_cancelled()
        sol = solutions[k]
        i = where.get((int(sol.frames[0]), int(sol.frames[-1])))
        if i is None:          # a piece of a split flight, or another program than the segments'
            continue
        a = prob.index(sol.frames[0])
        other = solve_relaxed(prob, prob.segment(i), q_init=q0[a:a + len(sol.frames)],
                              cancel=log.cancelled, physics=physics)
        if other.status == "cancelled":
            from ..log import Cancelled
            raise Cancelled("cancelled by the user")
        px_lin = _reprojection_px(prob, sol)
        note = {"linear": {"objective": float(sol.stats["objective"]), "reprojection_px": px_lin,
                           "iterations": int(sol.iterations)},
                "propagated": {"objective": float(other.stats["objective"]), "status": other.status,
                               "reprojection_px": _reprojection_px(prob, other),
                               "iterations": int(other.iterations)}}
        # objectives within the stopping rule's tolerance are the same optimum: keep the first
        margin = float(prob.settings.objective_tol) * abs(float(sol.stats["objective"]))
        if other.status in done and (sol.status not in done
                                     or other.stats["objective"] < sol.stats["objective"] - margin):
            other.stats["start"] = dict(note, kept="propagated")
            other.seconds += sol.seconds
            solutions[k] = other
            log.info(f"frames {sol.frames[0]}..{sol.frames[-1]}: solved again from the images' start "
                     f"({px_lin:.1f} px from the linear one, {note['propagated']['reprojection_px']:.1f} px now)")
        else:
            sol.stats["start"] = dict(note, kept="linear")
            sol.seconds += other.seconds
    return solutions


def _reprojection_px(prob, sol):
    """Mean pixel error of a segment's solution over its observations."""
    from ..skeleton import forward_kinematics
    a = prob.index(sol.frames[0])
    sl = slice(a, a + len(sol.frames))
    X = forward_kinematics(sol.q, prob.lengths)
    Xc = np.einsum("kab,kjb->kja", prob.cam_R[sl], X) + prob.cam_t[sl][:, None]
    uv = prob.cam_f[sl][:, None, None] * Xc[..., :2] / Xc[..., 2:3] + prob.cam_c[sl][:, None]
    obs, w = prob.uv[sl], prob.w[sl]
    m = (w > 0) & np.isfinite(obs[..., 0])
    if not m.any():
        return 0.0
    e = np.linalg.norm(uv[:, None] - np.nan_to_num(obs), axis=-1)
    return float(e[m].mean())


def _pull_sigma():
    s = np.full(N_DOFS, PULL_ANGLE_RAD)
    s[:3] = PULL_ROOT_M
    return s


def _bounds(prob):
    lo = np.minimum(DOF_LOWER, prob.key_q.min(axis=0))
    hi = np.maximum(DOF_UPPER, prob.key_q.max(axis=0))
    return lo, hi


class _Batch:
    """K independent per-frame fits, solved together.

    Every element has its frame index ``i`` (into ``prob.frames``), a prior pose
    and its weights, contact targets for all 18 points with per-axis weights, and
    a floor mask for the four foot points.
    """

    def __init__(self, prob, lo, hi):
        self.prob = prob
        self.lo, self.hi = lo, hi
        s = prob.settings
        self.noise = float(s.noise_px)
        self.robust = s.robust
        self.c = float(s.robust_scale_px) / self.noise
        self.sole = np.array([prob.sole_height(p) for p in names.FOOT_CONTACT_POINTS])

    def solve(self, q0, i, prior, prior_sigma, con_x, con_w, floor_on, iters, depth_ref=None):
        """Fits of K frames.

        Parameters
        ----------
        q0 : (K, 37) start; i : (K,) frame indices; prior (K, 37), prior_sigma (37,)
        con_x : (K, 18, 3) contact targets; con_w : (K, 18, 3) their weights (1/m, 0 = none)
        floor_on : (K, 4) bool: foot point kept above the floor (out of contact)
        depth_ref : (K, 3), optional
            Root positions whose distance from the camera the fit is pulled to
            (``DEPTH_M``): one view does not see how far the body is, and a pass
            left alone drifts along the viewing ray.
        """
        from ..keyframes.fit import fk_with_jacobian
        prob = self.prob
        K = len(q0)
        L = prob.lengths
        R, t = prob.cam_R[i], prob.cam_t[i]
        f, cc = prob.cam_f[i], prob.cam_c[i]
        obs = prob.uv[i]                                     # (K, S, 18, 2)
        w_obs = np.where(np.isfinite(obs[..., 0]), prob.w[i], 0.0)   # (K, S, 18)
        obs = np.nan_to_num(obs)
        sw = np.sqrt(w_obs) / self.noise
        inv_sig = 1.0 / np.broadcast_to(prior_sigma, q0.shape)

        def evaluate(q):
            X, J = fk_with_jacobian(q, L)
            J = J[:, :, :N_DOFS].reshape(K, _N_POINTS, 3, N_DOFS)
            Xc = X @ R.transpose(0, 2, 1) + t[:, None, :]
            z = Xc[..., 2:3]
            uv = f[:, None, None] * Xc[..., :2] / z + cc[:, None, :]
            JXc = (R[:, None] @ J)                                  # (K, 18, 3, 37)
            duv = (f[:, None, None, None] / z[..., None]) * (
                JXc[:, :, :2] - (Xc[..., :2, None] / z[..., None]) * JXc[:, :, 2:3])
            e = (uv[:, None] - obs) * sw[..., None]          # (K, S, 18, 2) in noise units
            if self.robust == "l2":
                srw = np.ones(e.shape[:3] + (1,))
            else:
                # iteratively reweighted: the Cauchy weight of each observation
                srw = (1.0 / np.sqrt(1.0 + np.sum(e ** 2, axis=-1) / self.c ** 2))[..., None]
            r_img = (e * srw).reshape(K, -1)
            J_img = (duv[:, None] * (sw[..., None] * srw)[..., None]).reshape(K, -1, N_DOFS)
            r_con = ((X - con_x) * con_w).reshape(K, -1)
            J_con = (J * con_w[..., None]).reshape(K, -1, N_DOFS)
            below = floor_on & (X[:, _FOOT, 2] < self.sole)
            fw = below / FLOOR_M
            r_fl = (X[:, _FOOT, 2] - self.sole) * fw
            J_fl = J[:, _FOOT, 2] * fw[..., None]
            r = np.concatenate([r_img, r_con, r_fl], axis=1)
            Jm = np.concatenate([J_img, J_con, J_fl], axis=1)
            return r, Jm, X

        if depth_ref is None:
            ray = np.zeros((K, 3))
            depth_ref = np.zeros((K, 3))
        else:
            # camera centre -> reference root, unit
            centre = -np.einsum("kba,kb->ka", R, t)
            ray = depth_ref - centre
            ray /= np.linalg.norm(ray, axis=1, keepdims=True)
        D = ray[:, :, None] * ray[:, None, :] / DEPTH_M ** 2          # (K, 3, 3)

        def total(q, r):
            dd = np.einsum("ka,ka->k", q[:, :3] - depth_ref, ray) / DEPTH_M
            return np.sum(r ** 2, axis=1) + np.sum(((q - prior) * inv_sig) ** 2, axis=1) + dd ** 2

        q = np.clip(q0, self.lo, self.hi)
        lam = np.full(K, 1e-3)
        r, Jm, X = evaluate(q)
        cost = total(q, r)
        P = inv_sig ** 2
        diag = np.arange(N_DOFS)
        for _ in range(iters):
            Jt = Jm.transpose(0, 2, 1)
            H = Jt @ Jm
            g = (Jt @ r[..., None])[..., 0] + P * (q - prior)
            H[:, diag, diag] += P
            H[:, :3, :3] += D
            g[:, :3] += (D @ (q[:, :3] - depth_ref)[..., None])[..., 0]
            d = H[:, diag, diag]
            H[:, diag, diag] += lam[:, None] * np.maximum(d, 1e-9)
            step = -np.linalg.solve(H, g[..., None])[..., 0]
            q_new = np.clip(q + step, self.lo, self.hi)
            r_new, J_new, X_new = evaluate(q_new)
            c_new = total(q_new, r_new)
            ok = c_new <= cost
            q[ok], r[ok], Jm[ok], X[ok], cost[ok] = q_new[ok], r_new[ok], J_new[ok], X_new[ok], c_new[ok]
            lam = np.clip(np.where(ok, lam * 0.3, lam * 10.0), 1e-7, 1e6)
            if np.all(ok & (np.abs(step) < STEP_TOL).all(axis=1)):
                break
        return q, X


def _with_linear_prior(mean, sigma, q_lin):
    """The pull ``(mean, sigma)`` combined with the weak prior towards the linear
    interpolation (``LINEAR_PRIOR_RAD``, angles only): one Gaussian, (K, 37) each."""
    s_lin = np.full(N_DOFS, LINEAR_PRIOR_RAD)
    s_lin[:3] = np.inf
    p1 = 1.0 / np.broadcast_to(sigma, mean.shape) ** 2
    p2 = np.broadcast_to(1.0 / s_lin ** 2, mean.shape)
    m = (p1 * mean + p2 * q_lin) / (p1 + p2)
    return m, 1.0 / np.sqrt(p1 + p2)


def _contact_schedule(prob):
    """Per frame index: ``{point index: phase}`` of the ground and fixed phases."""
    F = prob.n_frames
    sched = [dict() for _ in range(F)]
    for ph in list(prob.ground) + list(prob.fixed):
        for fr in range(ph.start, ph.end + 1):
            sched[prob.index(fr)][_P[ph.point]] = ph
    return sched


def _ground_points(prob):
    return {id(ph) for ph in prob.ground}


def propagated_motion(prob, velocity_share=None, refit=True):
    """Starting poses at every frame: per-frame fits propagated from the keyframes.

    Parameters
    ----------
    prob : ActorProblem
    velocity_share : float, optional
        The prediction of frame k+1 is the fit of frame k plus this share of its
        velocity (default ``VELOCITY_SHARE``; 0 = the previous fit itself).
    refit : bool
        Refit every interior frame from the blend of the two passes.

    Returns
    -------
    q : ndarray (F, 37)
        Equal to the key poses at the keyframes; within the joint limits
        (widened to hold the key poses).
    """
    with single_blas_thread():
        return _propagated_motion(prob, velocity_share, refit)


def _propagated_motion(prob, velocity_share, refit):
    vs = VELOCITY_SHARE if velocity_share is None else float(velocity_share)
    F = prob.n_frames
    keys = [prob.index(k) for k in prob.key_frames]
    lo, hi = _bounds(prob)
    q = np.empty((F, N_DOFS))
    for ka, kq in zip(keys, prob.key_q):
        q[ka] = kq
    q_lin = np.stack([np.interp(np.arange(F), keys, prob.key_q[:, d]) for d in range(N_DOFS)], axis=1)
    pieces = [(a, b) for a, b in zip(keys[:-1], keys[1:]) if b - a > 1]
    if not pieces:
        return q
    batch = _Batch(prob, lo, hi)
    sched = _contact_schedule(prob)
    sigma = _pull_sigma()
    out = _passes(prob, pieces, keys, vs, batch, sched, sigma, q_lin, lo, hi)
    for n, (a, b) in enumerate(pieces):
        fw, bw = out[2 * n], out[2 * n + 1][::-1]
        tt = (np.arange(a + 1, b) - a) / (b - a)
        wf = 0.5 * (1.0 + np.cos(np.pi * tt))
        q[a + 1:b] = wf[:, None] * fw + (1.0 - wf[:, None]) * bw
    if refit:
        q = _refit(prob, q, keys, batch, sched, sigma, q_lin)
    return q


def _passes(prob, pieces, keys, vs, batch, sched, sigma, q_lin, lo, hi):
    """The forward and backward pass of every piece: ``[fw_0, bw_0, fw_1, ...]``, each
    (frames of the pass, 37) in the order the pass visits them."""
    from ..skeleton import forward_kinematics
    ground = _ground_points(prob)
    Xkey = forward_kinematics(prob.key_q, prob.lengths)
    # passes: (start index, direction, frame sequence)
    passes = []
    for n, (a, b) in enumerate(pieces):
        passes.append((a, +1, list(range(a + 1, b)), keys.index(a)))
        passes.append((b, -1, list(range(b - 1, a, -1)), keys.index(b)))
    E = len(passes)
    M = max(len(p[2]) for p in passes)
    out = [np.empty((len(p[2]), N_DOFS)) for p in passes]
    prev = np.array([prob.key_q[p[3]] for p in passes])
    prev2 = prev.copy()
    Xprev = np.array([Xkey[p[3]] for p in passes])
    held = [dict() for _ in range(E)]          # point index -> place, per pass
    # contacts at the starting keyframe: held where the key pose puts them
    for e, p in enumerate(passes):
        for j, ph in sched[p[0]].items():
            held[e][j] = _place(ph, Xprev[e, j], prob)
    for s in range(M):
        i = np.array([p[2][min(s, len(p[2]) - 1)] for p in passes])
        pred = np.clip(prev + vs * (prev - prev2), lo, hi)
        con_x = np.zeros((E, _N_POINTS, 3))
        con_w = np.zeros((E, _N_POINTS, 3))
        floor_on = np.ones((E, 4), bool)
        for e in range(E):
            active = sched[i[e]]
            for j in list(held[e]):
                if j not in active:
                    del held[e][j]
            for j, ph in active.items():
                if j in held[e]:
                    con_x[e, j] = held[e][j]
                    con_w[e, j] = 1.0 / CONTACT_M
                elif ph.target is not None:
                    con_x[e, j] = ph.target
                    con_w[e, j] = 1.0 / CONTACT_M
                elif id(ph) in ground:
                    # first frame of a phase with no known place: the sole at the floor only
                    con_x[e, j, 2] = prob.sole_height(ph.point)
                    con_w[e, j, 2] = 1.0 / CONTACT_M
            for k, j in enumerate(_FOOT):
                if j in active:
                    floor_on[e, k] = False
        mean, sig = _with_linear_prior(pred, sigma, q_lin[i])
        qs, X = batch.solve(pred, i, mean, sig, con_x, con_w, floor_on, MAX_ITER, q_lin[i, :3])
        for e, p in enumerate(passes):
            if s < len(p[2]):
                out[e][s] = qs[e]
                for j, ph in sched[i[e]].items():
                    if j not in held[e]:
                        held[e][j] = _place(ph, X[e, j], prob)
        prev2, prev = prev, qs
    return out


def _place(ph, x, prob):
    """Where a contact is held: its known place, else ``x`` (a ground one at the floor)."""
    if ph.target is not None:
        return np.asarray(ph.target, float)
    x = np.array(x, float)
    if any(ph is g for g in prob.ground):
        x[2] = prob.sole_height(ph.point)
    return x


def _refit(prob, q, keys, batch, sched, sigma, q_lin):
    """Every interior frame refitted from (and pulled to) ``q``, contacts at their mean place."""
    from ..skeleton import forward_kinematics
    F = prob.n_frames
    interior = np.array(sorted(set(range(F)) - set(keys)))
    if len(interior) == 0:
        return q
    X = forward_kinematics(q, prob.lengths)
    places = {}
    for ph in list(prob.ground) + list(prob.fixed):
        if ph.target is not None:
            places[id(ph)] = np.asarray(ph.target, float)
        else:
            seg = X[prob.index(ph.start):prob.index(ph.end) + 1, _P[ph.point]]
            places[id(ph)] = _place(ph, seg.mean(axis=0), prob)
    K = len(interior)
    con_x = np.zeros((K, _N_POINTS, 3))
    con_w = np.zeros((K, _N_POINTS, 3))
    floor_on = np.ones((K, 4), bool)
    for k, i in enumerate(interior):
        for j, ph in sched[i].items():
            con_x[k, j] = places[id(ph)]
            con_w[k, j] = 1.0 / CONTACT_M
        for m, j in enumerate(_FOOT):
            if j in sched[i]:
                floor_on[k, m] = False
    out = q.copy()
    mean, sig = _with_linear_prior(q[interior], sigma * PULL_REFIT, q_lin[interior])
    out[interior] = batch.solve(q[interior], interior, mean, sig, con_x, con_w,
                                floor_on, REFIT_ITER, q_lin[interior, :3])[0]
    return out
