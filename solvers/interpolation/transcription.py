"""One segment as a nonlinear program, solved by IPOPT through casadi.

Decision variables (``layout``): the free B-spline controls of every dof (the
first and last controls are the key poses: a clamped spline interpolates
them, so segments meet at the keyframes), four friction-cone coefficients
(>= 0, units of ``m g``) per ground application point and frame in contact, a
3D force per fixed contact and frame, and the places of contact phases no
keyframe fixes.

Constraints ``g(x) = 0``: the six root rows of the equations of motion at
every frame; ground contacts at every frame whose pose is free (the point at
its place, z = sole height; when heel and ball of one foot both touch, the
ball keeps only its height and the heel-ball line: the heel-ball distance is
rigid, a sixth row would be redundant); fixed contacts; distances.  Joint
limits are bounds on the controls (a B-spline lies in the hull of its
controls).

Objective: robust reprojection (``Settings.robust``) of every weighted
observation in units of the pixel noise + ``torque_weight`` sum |u / (m g 1 m)|^2
(the shoulders' x ``shoulder_torque_factor``)
+ ``accel_weight`` sum |qdd dt^2|^2 + ``prior_weight`` sum |q - q_linear|^2 (with
``out_of_plane_prior_weight`` on the abductions, twists, bends and toe-outs,
``clavicle_prior_weight`` on the clavicles) +
``force_weight`` sum |beta|^2.

The program goes to IPOPT as casadi Callbacks over one :class:`Oracle`
(``oracle``), which evaluates the mapped per-frame functions once per iterate
and writes its outputs straight into IPOPT's buffers.  Start: the given motion
(default: the linear interpolation of the key poses) with, per frame, the
non-negative contact forces that best explain its root rows.
"""

import time

import numpy as np

from ..skeleton.definition import N_DOFS
from . import framemodel
from .layout import Layout, bounds, initial_guess
from .oracle import CONTACT_SCALE, Oracle
from ..blas_threads import single_threaded_blas

__all__ = ["solve_segment", "SegmentProgram", "SegmentSolution", "initial_forces", "IPOPT_SUCCESS"]

N_D = N_DOFS


def initial_forces(orc, x0):
    """Per frame, the friction-cone coefficients (>= 0) that best explain the root rows of
    the starting motion (non-negative least squares), written into ``x0``."""
    from scipy.optimize import nnls
    lay = orc.lay
    c = orc.evaluate(x0, True)
    o = 3 * N_D
    nb = framemodel.N_APPLY * framemodel.N_BASIS
    reg = np.sqrt(max(orc.w_force, 1e-6) / max(orc.w_torque, 1e-6)) * 1e-2
    for t in range(orc.n):
        cols = lay.beta_idx[t].reshape(-1)
        act = cols >= 0
        if not act.any():
            continue
        beta = x0[cols[act]]
        A = c["J_root"][t][:, o:o + nb][:, act]
        r0 = c["root"][t] - A @ beta                      # root rows without these forces
        AA = np.vstack([A, reg * np.eye(act.sum())])
        bb = np.concatenate([-r0, np.zeros(act.sum())])
        x0[cols[act]] = nnls(AA, bb, maxiter=200)[0]
    orc.cache_key = None
    return x0


# ---------------------------------------------------------------------------
# IPOPT through casadi

def fix_end_velocity(lay, seg, x, lbx, ubx, end, v):
    """Hold the velocity at the first (``end=0``) or last frame at ``v`` (37,); a NaN
    entry leaves that dof's velocity free.

    A clamped spline's end velocity depends on its two end controls only; the
    outer one is the key pose, so the next one is fixed (bounds lower = upper).
    """
    for dofs, nc, B0, B1, B2, idx in lay.groups:
        if end == 0:
            outer, inner, i_in = seg.q_start[dofs], 1, idx[1]
            b_out, b_in = B1[0, 0], B1[0, 1]
        else:
            outer, inner, i_in = seg.q_end[dofs], nc - 2, idx[nc - 2]
            b_out, b_in = B1[-1, -1], B1[-1, -2]
        value = (np.asarray(v, float)[dofs] - b_out * outer) / b_in
        held = np.isfinite(value)
        i_in = np.asarray(i_in)[held]
        x[i_in] = value[held]
        lbx[i_in] = value[held]
        ubx[i_in] = value[held]


def variable_scaling(orc, x0, lam_g0):
    """Per-variable scale ``1 / sqrt(H_ii)`` from the Gauss-Newton Hessian at ``x0``
    (clipped to 1e-4..1e2; 1 where the diagonal vanishes)."""
    data = orc.hess(x0, 1.0, lam_g0)
    H = orc.H_sp
    rows = H.indices
    cols = np.repeat(np.arange(H.shape[1]), np.diff(H.indptr))
    diag = np.zeros(H.shape[0])
    on = rows == cols
    diag[rows[on]] = data[on]
    scale = np.where(diag > 1e-12, 1.0 / np.sqrt(np.maximum(diag, 1e-12)), 1.0)
    return np.clip(scale, 1e-4, 1e2)


def _callback_class():
    import casadi as ca

    class _CB(ca.Callback):
        """A casadi Function whose outputs a Python function writes into casadi's buffers."""

        def __init__(self, name, fn, sp_in, sp_out):
            ca.Callback.__init__(self)
            self.fn, self.sp_in, self.sp_out = fn, sp_in, sp_out
            self.construct(name, {})

        def get_n_in(self):
            return len(self.sp_in)

        def get_n_out(self):
            return len(self.sp_out)

        def get_sparsity_in(self, i):
            return self.sp_in[i]

        def get_sparsity_out(self, i):
            return self.sp_out[i]

        def has_eval_buffer(self):
            return True

        def eval_buffer(self, arg, res):
            # empty inputs (the parameter vector) and unrequested outputs come as None; ``fn``
            # is told which outputs are wanted and may return None for the others
            ins = [np.frombuffer(a, dtype=np.float64) if a is not None else None for a in arg]
            outs = self.fn(*ins, wanted=[r is not None for r in res])
            for r, o in zip(res, outs):
                if r is not None:
                    np.frombuffer(r, dtype=np.float64)[:] = o
            return 0

    return _CB


def _casadi_sparsity(S):
    import casadi as ca
    S = S.tocsc()
    return ca.Sparsity(S.shape[0], S.shape[1], S.indptr.tolist(), S.indices.tolist())


class SegmentSolution:
    """Outcome of one segment's program.

    Attributes
    ----------
    x : ndarray
    q, qd, qdd : ndarray (n, 37)
    u : ndarray (n, 31)
        Joint torques (N m).
    forces : ndarray (n, 6, 3)
        Ground force at each application point (``framemodel.APPLY_POINTS``:
        the four sole points, then the toe tips) (N), zero when not in contact.
    fixed_forces : dict point -> ndarray (n, 3)
    root : ndarray (n, 6)
        Root rows residual (units of m g).
    targets : (ground, fixed, distance) locations as solved
    status : str
        ``"converged"`` or why not.
    message : str
    ipopt_status : str
    iterations : int
    seconds : float
    stats : dict
    """

    def __init__(self, **kw):
        self.__dict__.update(kw)


IPOPT_SUCCESS = ("Solve_Succeeded", "Solved_To_Acceptable_Level")
IMAGE_CURVATURE = "auto"


def _violation(lbg, ubg, g):
    """Largest violation of ``lbg <= g <= ubg`` (0 when met)."""
    g = np.asarray(g).ravel()
    return max(float(np.max(lbg - g, initial=0.0)), float(np.max(g - ubg, initial=0.0)))


class _CurvatureSwitch:
    """Switch the image term's residual curvature on (``Oracle.image_curvature``) at the
    first iteration whose objective rose above the previous one's.

    A Gauss-Newton Hessian leaves out the residuals times the projections' second
    derivatives; along directions that move points along their camera rays that is
    most of the image term's curvature, the steps overshoot and IPOPT's filter
    alternates between lowering the objective and restoring the constraints (measured:
    a 42-frame segment of the OpenSim walk, 122 iterations with the neck swinging
    0.3 rad back and forth; 20 with the curvature).  A rising objective is the sign of
    it.  Not from the start: far from the images the residuals are large and their
    curvature holds the first steps back, and the take-off segment of the DeepMimic
    jump then ended in a worse local optimum (objective 2374 against 2330, joint error
    5.5 cm against 3.1); a segment whose objective falls at every iteration is solved as
    before, iterate for iterate.
    """

    def __init__(self, orc, lbg, ubg, constraint_tol):
        self.orc, self.lbg, self.ubg = orc, lbg, ubg
        self.limit = 10.0 * constraint_tol
        self.f_prev = None
        self.iteration = -1
        self.since = None           # the iteration it was switched on at

    def __call__(self, f, g):
        """Called with the objective and constraints of every iterate, the start first."""
        self.iteration += 1
        if self.orc.image_curvature:
            return
        if self.f_prev is not None and f > self.f_prev:
            if _violation(self.lbg, self.ubg, g) <= self.limit:
                self.orc.image_curvature = True
                self.since = self.iteration
        self.f_prev = f


# A cold solve whose constraint violation has not come below its best for this many
# iterations, while still far from feasible, is cycling: measured on the DeepMimic walk of
# table 1 (seed 1, 38 frames), IPOPT repeated a six-iteration cycle at mu 0.1 from
# iteration 20 to the 150 allowed (12 s), its best violation 8.8e-3 at iteration 12; the
# "auto" start's retry from the images' start then converged.  Off unless asked for
# (``ipopt_options["stall_iterations"]``): only where such a retry follows.
STALL_ITERATIONS = 30


class _StallWatch:
    """True once the constraint violation has not improved on its best (by 1 %) for
    ``iterations`` iterations while above ``limit``."""

    def __init__(self, lbg, ubg, limit, iterations):
        self.lbg, self.ubg, self.limit, self.iterations = lbg, ubg, limit, int(iterations)
        self.best = np.inf
        self.since = 0

    def __call__(self, g):
        viol = _violation(self.lbg, self.ubg, g)
        if viol < 0.99 * self.best:
            self.best, self.since = viol, 0
        else:
            self.since += 1
        return viol > self.limit and self.since >= self.iterations


def solve_segment(prob, seg, q_init=None, cancel=None, ipopt_options=None, physics=True,
                  root_curvature="none", x_init=None, end_velocities=(None, None)):
    """Solve one segment's program.

    Parameters
    ----------
    prob : ActorProblem
    seg : Segment
    q_init : ndarray (n, 37), optional
        Starting motion (default: linear interpolation of the key poses).
    cancel : callable, optional
        Polled at every IPOPT iteration; returning True stops the solve
        (status ``cancelled``).
    ipopt_options : dict, optional
        Extra IPOPT options (``{"max_iter": 50}``...), and three of this
        module's: ``image_curvature`` (True, False or "auto", the default: see
        ``_CurvatureSwitch``), ``contact_curvature`` (bool, default False) and
        ``stall_iterations`` (int: stop, not converged, a solve that has come no
        nearer its constraints for that many iterations while far from feasible;
        default None, never).
    physics : bool
        False solves the image + smoothness problem alone (no root rows, no
        forces, no torque term): the "without physics" comparison.
    root_curvature : str
        Diagnostic (see ``Oracle``).
    x_init : ndarray, optional
        A full starting vector (a previous solution of this segment).
    end_velocities : (ndarray (37,) or None, ndarray (37,) or None)
        Velocities to hold at the first and last frame (continuity with the
        neighbouring segments); None leaves an end free.

    Returns
    -------
    SegmentSolution
    """
    program = SegmentProgram(prob, seg, q_init=q_init, physics=physics, root_curvature=root_curvature,
                             end_velocities=end_velocities)
    return program.solve(x_init=x_init, cancel=cancel, ipopt_options=ipopt_options)


class SegmentProgram:
    """One segment's program, built once and solved one or more times.

    The layout, the oracle (its sparsity patterns and constant terms), the
    constraint bounds and the start are built here; :meth:`solve` runs IPOPT from the start or from a
    given vector.  ``relax.solve_relaxed`` solves the program twice, the second time
    with a lighter pull on the swing (:meth:`reweight`), without building it again
    (measured on a 20-frame segment: the set-up is a quarter of a 3-iteration
    re-solve).  Arguments as :func:`solve_segment`.
    """

    def __init__(self, prob, seg, q_init=None, physics=True, root_curvature="none",
                 end_velocities=(None, None)):
        import casadi  # noqa: F401
        # with casadi loaded, the first segment of a process finds every OpenBLAS
        single_threaded_blas()
        t_start = time.perf_counter()
        self.prob, self.seg, self.physics = prob, seg, physics
        self.end_velocities = end_velocities
        lay = self.lay = Layout(seg, prob.dt, prob.settings)
        orc = self.orc = Oracle(prob, seg, lay, physics=physics, root_curvature=root_curvature)
        x0 = initial_guess(prob, seg, lay, q_init)
        orc.x_target0 = x0[lay.n_ctrl + lay.n_force:].copy()
        self._x_guess = x0
        self._forces_done = False
        self.lbg = np.zeros(orc.ng)
        self.ubg = np.zeros(orc.ng)
        self.ubg[6 * seg.n + orc.above_rows] = np.inf            # soles above the floor: inequalities
        self.lbg[6 * seg.n + orc.below_rows] = -np.inf           # a rolling ball under its reach
        if not physics:
            self.lbg[:6 * seg.n] = -np.inf
            self.ubg[:6 * seg.n] = np.inf
        self._solved = False          # the first solve's set-up counts the building
        self._sp = None               # casadi sparsities of the Jacobian and the Hessian
        self.build_seconds = time.perf_counter() - t_start

    def reweight(self, settings):
        """Solve next with ``settings``, which may differ from the program's in the pull
        on the key poses' interpolation (``prior_weight``, ``swing_prior_weight``,
        ``out_of_plane_prior_weight``, ``clavicle_prior_weight``) and the acceleration weight (``accel_weight``,
        ``relaxed_accel_factor``) alone.  False (and the program unchanged) when the new
        weights would change the Hessian's pattern (a weight of zero): build a new
        program then."""
        from dataclasses import replace
        keep = ("prior_weight", "swing_prior_weight", "out_of_plane_prior_weight",
                "clavicle_prior_weight", "accel_weight", "relaxed_accel_factor")
        if replace(settings, **{k: getattr(self.prob.settings, k) for k in keep}) != self.prob.settings:
            raise ValueError("reweight: only the prior and acceleration weights may change")
        if not self.orc.reweight(settings):
            return False
        self.prob = replace(self.prob, settings=settings)
        return True

    def _start(self, x_init):
        lay, seg = self.lay, self.seg
        if x_init is not None:
            x0 = np.array(x_init, float, copy=True)
        else:
            if self.physics and not self._forces_done:
                initial_forces(self.orc, self._x_guess)
                self._forces_done = True
            x0 = self._x_guess.copy()
        lbx, ubx = bounds(seg, lay)
        # a rolling heel (Oracle.rolling) carries no load: the ball takes it as the heel lifts
        for t, point in self.orc.rolling:
            if point.startswith("ankle"):
                cols = lay.beta_idx[t, framemodel.APPLY_POINTS.index(point)]
                if cols[0] >= 0:
                    lbx[cols] = ubx[cols] = x0[cols] = 0.0
        for end, v in enumerate(self.end_velocities):
            if v is not None:
                fix_end_velocity(lay, seg, x0, lbx, ubx, end, v)
        if not self.physics:
            lbx[lay.n_ctrl:lay.n_ctrl + lay.n_force] = 0.0
            ubx[lay.n_ctrl:lay.n_ctrl + lay.n_force] = 0.0
            x0[lay.n_ctrl:lay.n_ctrl + lay.n_force] = 0.0
        return x0, lbx, ubx

    def solve(self, x_init=None, cancel=None, ipopt_options=None):
        """Run IPOPT from the start (or ``x_init``); see :func:`solve_segment`.

        Returns
        -------
        SegmentSolution
            Its ``seconds`` count this solve (the first one also the program's
            building).
        """
        import casadi as ca
        t_start = time.perf_counter()
        t_build = 0.0 if self._solved else self.build_seconds
        self._solved = True
        prob, seg, lay, orc, physics = self.prob, self.seg, self.lay, self.orc, self.physics
        s = prob.settings
        ipopt_options = dict(ipopt_options or {})
        orc.n_eval = dict.fromkeys(orc.n_eval, 0)
        orc.t_eval = dict.fromkeys(orc.t_eval, 0.0)
        orc.contact_curvature = ipopt_options.pop("contact_curvature", False)
        # the image term's residual curvature: "auto" (the default) switches it on at the first
        # iteration the objective rises (see _CurvatureSwitch), True from the start, False never
        curvature = ipopt_options.pop("image_curvature", IMAGE_CURVATURE)
        if curvature not in (True, False, "auto", 0, 1):
            raise ValueError(f"image_curvature: expected True, False or 'auto', got {curvature!r}")
        orc.image_curvature = curvature is True or curvature == 1
        stall = ipopt_options.pop("stall_iterations", None)
        if stall is not None and (isinstance(stall, bool) or int(stall) != stall or stall < 1):
            raise ValueError(f"stall_iterations: expected a positive whole number or None, got {stall!r}")
        x0, lbx, ubx = self._start(x_init)
        lbg, ubg = self.lbg, self.ubg
        CB = _callback_class()
        nx, ng = lay.nx, orc.ng
        spx = ca.Sparsity.dense(nx, 1)
        sp0 = ca.Sparsity(0, 0)
        sp1 = ca.Sparsity.dense(1, 1)
        spg = ca.Sparsity.dense(ng, 1)
        if self._sp is None:
            self._sp = (_casadi_sparsity(orc.J_sp), _casadi_sparsity(orc.H_sp))
        spJ, spH = self._sp

        # IPOPT works on y = x / scale: the Gauss-Newton Hessian at the start has a unit
        # diagonal, so metres of root travel and fractions of body weight weigh alike (the
        # diagonal spans 1e-3..1e6 unscaled, enough for MUMPS to misjudge the inertia).
        scale = variable_scaling(orc, x0, lam_g0=np.zeros(orc.ng))
        Jc = np.repeat(np.arange(orc.J_sp.shape[1]), np.diff(orc.J_sp.indptr))
        Hc = np.repeat(np.arange(orc.H_sp.shape[1]), np.diff(orc.H_sp.indptr))
        j_scale = scale[Jc]
        h_scale = scale[orc.H_sp.indices] * scale[Hc]

        def f_cb(y, p, wanted):
            return [orc.f(y * scale)]

        def g_cb(y, p, wanted):
            return [orc.g(y * scale)]

        # IPOPT asks grad_f and jac_g for the derivatives only (the values come from f and g)
        def gf_cb(y, p, wanted):
            x = y * scale
            gr = orc.gradient(x) * scale if wanted[1] else None
            return [orc.f(x) if wanted[0] else None, gr]

        def jg_cb(y, p, wanted):
            x = y * scale
            data = None
            if wanted[1]:
                data = orc.jacobian(x)
                data *= j_scale
            return [orc.g(x) if wanted[0] else None, data]

        def h_cb(y, p, lf, lg, wanted):
            data = orc.hess(y * scale, float(lf[0]), lg)
            data *= h_scale
            return [data]

        cbs = [CB("f", f_cb, [spx, sp0], [sp1]), CB("g", g_cb, [spx, sp0], [spg]),
               CB("grad_f", gf_cb, [spx, sp0], [sp1, spx]), CB("jac_g", jg_cb, [spx, sp0], [spg, spJ]),
               CB("hess_lag", h_cb, [spx, sp0, sp1, spg], [spH])]
        it_count = [0]
        stopped = [False]
        switch = _CurvatureSwitch(orc, lbg, ubg, s.constraint_tol) if curvature == "auto" else None
        watch = None if stall is None else _StallWatch(lbg, ubg, 10.0 * s.constraint_tol, stall)
        stalled = [False]

        def iter_cb(y, f, g, *rest, wanted=None):
            it_count[0] += 1
            if switch is not None:
                switch(float(f[0]), g)
            if cancel is not None and cancel():
                stopped[0] = True
                return [1.0]
            if watch is not None and watch(g):
                stalled[0] = True
                return [1.0]
            return [0.0]

        sp_out = [spx, sp1, spg, ca.Sparsity.dense(nx, 1), spg, sp0]
        itcb = CB("iteration", iter_cb, sp_out, [sp1])
        X = ca.MX.sym("x", nx)
        nlp = {"x": X, "f": cbs[0](X, ca.MX(0, 0)), "g": cbs[1](X, ca.MX(0, 0))}
        # With a Gauss-Newton Hessian the iterates reach the optimum long before the dual
        # infeasibility certifies it: stop once the objective has settled (relative change
        # below objective_tol for three iterations) with the constraints met.
        ip = {"print_level": 0, "sb": "yes", "max_iter": int(s.max_iter), "tol": float(s.tol),
              "mu_strategy": "adaptive", "linear_solver": "mumps",
              "constr_viol_tol": float(s.constraint_tol),
              "acceptable_tol": 1e9, "acceptable_dual_inf_tol": 1e10,
              "acceptable_constr_viol_tol": float(s.constraint_tol),
              "acceptable_compl_inf_tol": 1e-3, "acceptable_obj_change_tol": float(s.objective_tol),
              "acceptable_iter": 3}
        if s.hessian == "limited-memory":
            ip["hessian_approximation"] = "limited-memory"
        else:
            ip["hessian_approximation"] = "exact"
        ip.update(ipopt_options or {})
        opts = {"no_nlp_grad": True, "grad_f": cbs[2], "jac_g": cbs[3], "print_time": False,
                "iteration_callback": itcb, "ipopt": ip}
        if ip["hessian_approximation"] == "exact":
            opts["hess_lag"] = cbs[4]
        solver = ca.nlpsol(f"segment{seg.index}", "ipopt", nlp, opts)
        t_setup = time.perf_counter() - t_start + t_build
        res = solver(x0=x0 / scale, lbx=lbx / scale, ubx=ubx / scale, lbg=lbg, ubg=ubg)
        stats = solver.stats()
        x = np.asarray(res["x"], float).ravel() * scale
        sol = _finish(prob, seg, lay, orc, x, stats, stopped[0], it_count[0], t_start - t_build, t_setup,
                      physics, stalled=stall if stalled[0] else None)
        sol.stats["image_curvature_from"] = (0 if curvature is True or curvature == 1 else
                                             None if switch is None else switch.since)
        return sol


def _finish(prob, seg, lay, orc, x, stats, stopped, iterations, t_start, t_setup, physics, stalled=None):
    s = prob.settings
    c = orc.evaluate(x)
    n = seg.n
    # copies: the oracle's arrays are its cache, which the program's next solve overwrites
    # (a relaxed pass that fails returns the firm solution: its torques and root rows were the
    # relaxed pass's last iterate's: on CMU 01_01's last segment, exact tracks, the torques up
    # to 120 N m off and the root rows 0.010 m g, where the firm motion's own are 2e-6)
    Q = np.array(c["Q"], copy=True)
    forces = np.zeros((n, framemodel.N_APPLY, 3))
    D = framemodel.friction_basis(s.mu)
    for t in range(n):
        for k in range(framemodel.N_APPLY):
            if lay.beta_idx[t, k, 0] >= 0:
                forces[t, k] = orc.mg * D @ x[lay.beta_idx[t, k]]
    fixed_forces = {p: np.zeros((n, 3)) for p in lay.fixed_points}
    for t in range(n):
        for j, p in enumerate(lay.fixed_points):
            if lay.ffix_idx[t, j, 0] >= 0:
                fixed_forces[p][t] = orc.mg * x[lay.ffix_idx[t, j]]
    ipopt_status = stats.get("return_status", "unknown")
    g = orc.g(x)
    root_viol = float(np.max(np.abs(g[:6 * n]))) if physics else 0.0
    cr = g[6 * n:6 * n + orc.n_contact] / CONTACT_SCALE
    cr[orc.above_rows] = np.minimum(cr[orc.above_rows], 0.0)
    cr[orc.below_rows] = np.maximum(cr[orc.below_rows], 0.0)
    contact_viol = float(np.max(np.abs(cr))) if len(cr) else 0.0
    kr = g[6 * n + orc.n_contact:]
    key_viol = float(np.max(np.abs(kr))) if len(kr) else 0.0
    ok = (root_viol <= 2.0 * s.constraint_tol and contact_viol <= 2.0 * s.constraint_tol / CONTACT_SCALE
          and key_viol <= 1e-3)
    if stalled:
        ipopt_status = "Stalled"
    if stopped:
        status, message = "cancelled", "cancelled by the user"
    elif ipopt_status in IPOPT_SUCCESS and ok:
        status, message = "converged", ""
    elif ipopt_status == "Infeasible_Problem_Detected":
        status = "infeasible"
        message = (f"frames {seg.frames[0]}..{seg.frames[-1]}: no motion meets the contacts and physics "
                   "together; check the contact frames (a foot marked in contact that moves, or a flight "
                   "with no time to take off) or add a keyframe inside")
    else:
        status = "not_converged"
        why = (f"no nearer the constraints in {stalled} iterations" if stalled else ipopt_status)
        message = (f"frames {seg.frames[0]}..{seg.frames[-1]}: the solver stopped ({why}) after "
                   f"{iterations} iterations with root residual {root_viol * 100:.2g} % of body weight and "
                   f"contact error {contact_viol * 1000:.2g} mm; add a keyframe inside the segment or check "
                   "its contacts")
    targets = orc.targets(x)
    return SegmentSolution(
        x=x, q=Q[0], qd=Q[1], qdd=Q[2], u=np.array(c["u"], copy=True), forces=forces,
        fixed_forces=fixed_forces, root=np.array(c["root"], copy=True), targets=targets,
        status=status, message=message, ipopt_status=ipopt_status,
        iterations=int(stats.get("iter_count", iterations)), seconds=time.perf_counter() - t_start,
        stats={"setup_s": t_setup, "n_eval": dict(orc.n_eval), "t_eval": dict(orc.t_eval),
               "nx": lay.nx, "ng": orc.ng, "root_violation": root_viol,
               "contact_violation_m": contact_viol, "objective": float(orc.f(x)),
               "image_objective": float(c["img_f"])},
        frames=seg.frames.copy(), fixed_points=lay.fixed_points,
        z_forces=c["Z"][3 * N_D:].T.copy())
