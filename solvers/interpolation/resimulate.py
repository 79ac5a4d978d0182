"""Re-simulate a solution: forward dynamics of its torques and contact forces.

Two figures, per segment:

``qdd_defect``  at every frame, the accelerations that forward dynamics gives
                for the solution's pose, velocity, torques and forces,
                against the spline's accelerations (rad/s^2 or m/s^2): zero
                up to the root-row tolerance when the solution obeys its own
                equations of motion (a consistency check);
``drift_mm``    open-loop simulation from the segment's first frame (its pose
                and velocity) under the torques and forces interpolated
                linearly between frames (RK4, ``substeps`` per frame): the
                largest distance of a joint from the solution after
                ``horizon`` frames.  Open-loop human dynamics is unstable, so
                the drift grows with the horizon whatever the solver.

Forward dynamics is ``qdd = M^-1 (S^T u - (C + h - J^T f))``: the frame
function of ``framemodel`` at ``qdd = 0`` gives ``C + h - J^T f`` (with the
same contact model as the solve) and ``solvers.dynamics``' ``mass_matrix``
Function gives ``M``.
"""

import numpy as np

from ..skeleton import forward_kinematics
from ..skeleton.definition import N_DOFS, N_ROOT_DOFS
from . import framemodel

__all__ = ["resimulate", "ResimulationReport"]


class ResimulationReport:
    """Per-segment defects; see the module docstring."""

    def __init__(self, qdd_defect, drift_mm, horizon_frames):
        self.qdd_defect = qdd_defect
        self.drift_mm = drift_mm
        self.horizon_frames = horizon_frames

    def as_dict(self):
        return {"resimulation_qdd_defect_max": float(max(self.qdd_defect, default=0.0)),
                "resimulation_drift_mm_max": float(max(self.drift_mm, default=0.0)),
                "resimulation_drift_mm_per_segment": [round(float(d), 2) for d in self.drift_mm],
                "resimulation_horizon_frames": int(self.horizon_frames)}


class _ForwardDynamics:
    def __init__(self, prob, fixed_points, batch):
        import casadi as ca
        from ..dynamics.casadi_model import mass_matrix_function
        values = framemodel.frame_functions(tuple(fixed_points)).values
        self.V = values.map(batch)
        self.M = mass_matrix_function().map(batch)
        self.prob = prob
        self.consts = (prob.lengths, prob.params, prob.frame_soles(),
                       prob.settings.mu, prob.mass_kg * 9.81)
        self.mg = prob.mass_kg * 9.81
        self.ca = ca
        if batch == 1:
            mm = mass_matrix_function()
            self.V1, self.M1 = framemodel.Buffered(values), framemodel.Buffered(mm)
            sp = mm.sparsity_out(0)
            self._m_rows, self._m_cols = np.array(sp.row()), np.array(sp.get_col())

    def qdd1(self, q, qd, u, zf, cam):
        """:meth:`qdd` of one state (1, 37) through buffers: the same numbers, faster."""
        z = np.concatenate([q[0], qd[0], np.zeros(N_DOFS), zf[0]])
        _, u0, root0, _ = self.V1(z, *self.consts, cam)
        rhs = -np.concatenate([root0 * self.mg, u0])
        rhs[N_ROOT_DOFS:] += u[0]
        M = np.zeros((N_DOFS, N_DOFS))
        M[self._m_rows, self._m_cols] = self.M1(q[0], self.prob.lengths, self.prob.params)[0]
        try:
            return np.linalg.solve(M, rhs)[None, :]
        except np.linalg.LinAlgError:
            return np.full_like(q, np.nan)

    def qdd(self, q, qd, u, zf, cam):
        """Accelerations (B, 37) for states (B, 37), torques (B, 31), force parts (B, nzf)."""
        B = len(q)
        Z = np.concatenate([q, qd, np.zeros_like(q), zf], axis=1).T
        _, u0, root0, _ = self.V(Z, *self.consts, cam)
        res = np.concatenate([np.asarray(root0).T * self.mg, np.asarray(u0).T], axis=1)
        rhs = -res
        rhs[:, N_ROOT_DOFS:] += u
        M = np.asarray(self.M(q.T, self.prob.lengths, self.prob.params)).reshape(N_DOFS, B, N_DOFS)
        M = M.transpose(1, 0, 2)
        try:
            return np.linalg.solve(M, rhs[:, :, None])[:, :, 0]
        except np.linalg.LinAlgError:
            return np.full_like(q, np.nan)       # the simulation left the model's valid poses


def resimulate(prob, solutions, horizon=10, substeps=2):
    """Defects of re-simulating every segment (see the module docstring).

    Parameters
    ----------
    prob : ActorProblem
    solutions : list of SegmentSolution
    horizon : int
        Frames of open-loop simulation from each segment's start.
    substeps : int
        RK4 steps per frame.

    Returns
    -------
    ResimulationReport
    """
    cam = np.zeros((framemodel.N_CAM, 1))
    cam[12] = 1.0
    cam[11] = 1.0
    defects, drifts = [], []
    for sol in solutions:
        n = len(sol.frames)
        fd = _ForwardDynamics(prob, sol.fixed_points, n)
        camn = np.repeat(cam, n, axis=1)
        qdd = fd.qdd(sol.q, sol.qd, sol.u, sol.z_forces, camn)
        defects.append(float(np.max(np.abs(qdd - sol.qdd))))
        k = min(horizon, n - 1)
        fd1 = _ForwardDynamics(prob, sol.fixed_points, 1)
        h = prob.dt / substeps
        q, qd = sol.q[:1].copy(), sol.qd[:1].copy()

        def inputs(t):
            i = min(int(np.floor(t)), n - 2)
            a = t - i
            return ((1 - a) * sol.u[i:i + 1] + a * sol.u[i + 1:i + 2],
                    (1 - a) * sol.z_forces[i:i + 1] + a * sol.z_forces[i + 1:i + 2])

        def acc(t, q, qd):
            u, zf = inputs(t)
            return fd1.qdd1(q, qd, u, zf, cam)

        drift = 0.0
        for step in range(k * substeps):
            t = step / substeps
            k1v, k1a = qd, acc(t, q, qd)
            k2v, k2a = qd + 0.5 * h * k1a, acc(t + 0.5 / substeps, q + 0.5 * h * k1v, qd + 0.5 * h * k1a)
            k3v, k3a = qd + 0.5 * h * k2a, acc(t + 0.5 / substeps, q + 0.5 * h * k2v, qd + 0.5 * h * k2a)
            k4v, k4a = qd + h * k3a, acc(t + 1.0 / substeps, q + h * k3v, qd + h * k3a)
            q = q + h / 6 * (k1v + 2 * k2v + 2 * k3v + k4v)
            qd = qd + h / 6 * (k1a + 2 * k2a + 2 * k3a + k4a)
            if not (np.all(np.isfinite(q)) and np.all(np.isfinite(qd))):
                drift = float("inf")
                break
        else:
            i = k
            # an open-loop run may end finite but too far off for the rotations (measured on
            # the Rajagopal run's refit with the force rate 15): its drift is then infinite,
            # not a numpy overflow warning in the user's log
            with np.errstate(over="ignore", invalid="ignore"):
                X = forward_kinematics(q[0], prob.lengths)
            Xs = forward_kinematics(sol.q[i], prob.lengths)
            drift = float(np.max(np.linalg.norm(X - Xs, axis=-1))) * 1000.0
            if not np.isfinite(drift):
                drift = float("inf")
        drifts.append(drift)
    return ResimulationReport(defects, drifts, horizon)
