"""Where a segment's unknowns live in the program's vector ``x``.

Unknowns, in this order: the free B-spline controls of every dof group (the
first and last controls of every dof are the key poses, not unknowns; with
soft key poses, ``Segment.soft_keys``, they are unknowns too, and so is every
contact place), the
contact-force coefficients (frame by frame), the unknown contact places and
distances.  A frame ``t`` sees a *window* of ``x``: the controls whose basis
functions are non-zero at ``t`` (four per dof at most) and its own forces;
:class:`Layout` keeps, per frame, the window's indices into ``x``, the dof of
each control and its basis values for ``q``, ``qd`` and ``qdd``, so the chain
rule through the spline is a gather and a multiply.

Knots: uniform every ``fine_frames_per_control`` frames for the root and leg
dofs (a knot at every frame: the accelerations at the frames are free, so a
take-off or a landing can change them from one frame to the next) and
``coarse_frames_per_control`` for the upper body.  ``Settings.contact_breaks``
adds a double knot half-way between two frames whose contacts differ; it is
off: the dynamics hold at the frames only, and the extra piece between two
frames carried an unphysical impulse (a 20 cm jump of the centre of mass at a
take-off, measured).
"""

import numpy as np

from .. import names
from ..skeleton.definition import DOF_LOWER, DOF_UPPER, N_DOFS
from . import bspline, framemodel
from .problem import dof_groups

__all__ = ["Layout", "contact_breaks", "initial_guess", "bounds"]

_P = names.POINT_INDEX
N_D = N_DOFS
_FOOT_COL = {p: k for k, p in enumerate(names.FOOT_CONTACT_POINTS)}


def contact_breaks(seg):
    """Times (frames from the segment's start) between two frames whose contacts differ."""
    n = seg.n
    f0 = int(seg.frames[0])
    state = np.zeros((n, 0), bool)
    cols = []
    for ph in list(seg.ground) + list(seg.fixed):
        m = np.zeros(n, bool)
        m[ph.start - f0:ph.end - f0 + 1] = True
        cols.append(m)
    if not cols:
        return []
    state = np.stack(cols, axis=1)
    change = np.any(state[1:] != state[:-1], axis=1)
    return [t + 0.5 for t in np.flatnonzero(change)]


class Layout:
    """Where each unknown of a segment lives in ``x`` and how frames see it.

    Parameters
    ----------
    seg : Segment
    dt : float
    settings : Settings
    """

    def __init__(self, seg, dt, settings):
        self.n = n = seg.n
        self.dt = dt
        fine, coarse = dof_groups()
        fpc = {0: settings.fine_frames_per_control, 1: settings.coarse_frames_per_control}
        self.groups = []
        nx = 0
        # control index of each (dof, control) or -1 for the fixed ends
        self.ctrl = {}
        self.breaks = contact_breaks(seg) if settings.contact_breaks else []
        # soft key poses: the end controls (the end poses) are unknowns as well
        self.soft = bool(getattr(seg, "soft_keys", False))
        self.free = slice(0, None) if self.soft else slice(1, -1)
        for g, dofs in enumerate((fine, coarse)):
            knots = bspline.knot_vector(n, fpc[g], self.breaks)
            nc = len(knots) - 4
            B0, B1, B2 = bspline.basis_from_knots(knots, n, dt)
            idx = -np.ones((nc, len(dofs)), np.int64)
            n_free = nc if self.soft else nc - 2
            k = n_free * len(dofs)
            idx[self.free] = np.arange(nx, nx + k).reshape(n_free, len(dofs))
            nx += k
            self.groups.append((dofs, nc, B0, B1, B2, idx))
        self.n_ctrl = nx
        # contact forces
        self.fixed_points = tuple(sorted({ph.point for ph in seg.fixed}))
        nf = len(self.fixed_points)
        self.beta_idx = -np.ones((n, framemodel.N_APPLY, framemodel.N_BASIS), np.int64)
        self.ground_active = np.zeros((n, framemodel.N_APPLY), bool)
        f0 = int(seg.frames[0])
        for ph in seg.ground:
            self.ground_active[ph.start - f0:ph.end - f0 + 1, _FOOT_COL[ph.point]] = True
        for tip, toe in framemodel.TIP_OF.items():
            self.ground_active[:, framemodel.APPLY_POINTS.index(tip)] = self.ground_active[:, _FOOT_COL[toe]]
        for t in range(n):
            for k in range(framemodel.N_APPLY):
                if self.ground_active[t, k]:
                    self.beta_idx[t, k] = np.arange(nx, nx + framemodel.N_BASIS)
                    nx += framemodel.N_BASIS
        self.ffix_idx = -np.ones((n, max(nf, 0), 3), np.int64)
        for ph in seg.fixed:
            s = self.fixed_points.index(ph.point)
            for t in range(ph.start - f0, ph.end - f0 + 1):
                self.ffix_idx[t, s] = np.arange(nx, nx + 3)
                nx += 3
        self.n_force = nx - self.n_ctrl
        # unknown contact locations
        self.ground_target = []      # per ground phase: (x index of x, y) or None
        # with soft key poses the places the key poses gave are only the start
        for ph in seg.ground:
            if ph.target is None or self.soft:
                self.ground_target.append(np.array([nx, nx + 1]))
                nx += 2
            else:
                self.ground_target.append(None)
        self.fixed_target = []
        for ph in seg.fixed:
            if ph.target is None or self.soft:
                self.fixed_target.append(np.arange(nx, nx + 3))
                nx += 3
            else:
                self.fixed_target.append(None)
        self.distance_var = []
        for ph in seg.distance:
            if ph.length is None:
                self.distance_var.append(nx)
                nx += 1
            else:
                self.distance_var.append(None)
        self.nx = nx
        self.nz = framemodel.n_local(nf)
        self._frame_windows()

    def _frame_windows(self):
        """Per frame: the x indices a frame's z depends on and dz/dx there."""
        n = self.n
        cols = []          # per group: (n, w_g) arrays of x index, dof, b0, b1, b2
        for dofs, nc, B0, B1, B2, idx in self.groups:
            support = (np.abs(B0) + np.abs(B1) + np.abs(B2)) > 0
            w = int(support.sum(axis=1).max())
            ks = np.zeros((n, w), np.int64)
            valid_k = np.zeros((n, w), bool)
            for t in range(n):
                kk = np.flatnonzero(support[t])
                ks[t, :len(kk)] = kk
                valid_k[t, :len(kk)] = True
            # expand over the group's dofs: entry (t, a*len(dofs)+d)
            x = np.where(valid_k[:, :, None], idx[ks], -1).reshape(n, -1)
            dof = np.broadcast_to(dofs[None, None, :], (n, w, len(dofs))).reshape(n, -1)
            rows = np.arange(n)[:, None]
            b = [np.where(valid_k, Bm[rows, ks], 0.0)[:, :, None].repeat(len(dofs), 2).reshape(n, -1)
                 for Bm in (B0, B1, B2)]
            cols.append((x, dof, *b))
        self.w_x = np.concatenate([c[0] for c in cols], axis=1)
        self.w_dof = np.concatenate([c[1] for c in cols], axis=1)
        self.w_b = np.stack([np.concatenate([c[i] for c in cols], axis=1) for i in (2, 3, 4)])  # (3, n, W)
        # forces: local z offsets
        o = 3 * N_D
        beta_z = o + np.arange(framemodel.N_APPLY * framemodel.N_BASIS)
        f_z = o + framemodel.N_APPLY * framemodel.N_BASIS + np.arange(3 * len(self.fixed_points))
        self.f_zloc = np.concatenate([beta_z, f_z])
        self.f_x = np.concatenate([self.beta_idx.reshape(n, -1), self.ffix_idx.reshape(n, -1)], axis=1)
        # the full window of frame t: controls then forces
        self.win_x = np.concatenate([self.w_x, self.f_x], axis=1)
        self.W_ctrl = self.w_x.shape[1]

    # -- controls <-> trajectories ------------------------------------------------
    def controls(self, x, q_start, q_end):
        """Control matrices per group from ``x`` and the key poses."""
        out = []
        for dofs, nc, B0, B1, B2, idx in self.groups:
            C = np.empty((nc, len(dofs)))
            C[0] = q_start[dofs]
            C[-1] = q_end[dofs]
            C[self.free] = x[idx[self.free]]
            out.append(C)
        return out

    def trajectories(self, x, q_start, q_end):
        """``q, qd, qdd`` (n, 37) of the spline in ``x``."""
        Q = np.empty((3, self.n, N_D))
        for (dofs, nc, B0, B1, B2, idx), C in zip(self.groups, self.controls(x, q_start, q_end)):
            Q[0][:, dofs] = B0 @ C
            Q[1][:, dofs] = B1 @ C
            Q[2][:, dofs] = B2 @ C
        return Q

    def fit_controls(self, x, q, q_start, q_end):
        """Write into ``x`` the free controls that best reproduce poses ``q`` (n, 37)."""
        # positions at the frames, and the least acceleration between them: with double
        # knots a segment has more controls than frames, and a bare least-squares fit rings
        eps = 1e-3 * self.dt ** 2
        for dofs, nc, B0, B1, B2, idx in self.groups:
            if self.soft:
                A = np.vstack([B0, eps * B2])
                rhs = np.vstack([q[:, dofs], np.zeros_like(q[:, dofs])])
                x[idx] = np.linalg.lstsq(A, rhs, rcond=None)[0]
                continue
            rhs = q[:, dofs] - np.outer(B0[:, 0], q_start[dofs]) - np.outer(B0[:, -1], q_end[dofs])
            acc = -eps * (np.outer(B2[:, 0], q_start[dofs]) + np.outer(B2[:, -1], q_end[dofs]))
            A = np.vstack([B0[:, 1:-1], eps * B2[:, 1:-1]])
            C = np.linalg.lstsq(A, np.vstack([rhs, acc]), rcond=None)[0]
            x[idx[1:-1]] = C
        return x


def initial_guess(prob, seg, layout, q_init=None):
    """Starting point: ``q_init`` (default: linear interpolation of the key poses), body
    weight shared by the contacts, contact locations from the starting poses.

    Returns
    -------
    x0 : ndarray (nx,)
    """
    from ..skeleton import forward_kinematics
    n = seg.n
    x0 = np.zeros(layout.nx)
    if q_init is None:
        q_init = seg.key_interpolation()
    layout.fit_controls(x0, q_init, seg.q_start, seg.q_end)
    Q = layout.trajectories(x0, seg.q_start, seg.q_end)[0]
    # body weight over the ground points in contact at each frame (normal force 1 = m g)
    for t in range(n):
        act = np.flatnonzero(layout.ground_active[t])
        for k in act:
            x0[layout.beta_idx[t, k]] = 1.0 / (len(act) * framemodel.N_BASIS)
    P = forward_kinematics(Q, prob.lengths)
    f0 = int(seg.frames[0])
    for ph, tg in zip(seg.ground, layout.ground_target):
        if tg is not None:
            x0[tg] = P[ph.start - f0:ph.end - f0 + 1, _P[ph.point], :2].mean(axis=0)
    for ph, tg in zip(seg.fixed, layout.fixed_target):
        if tg is not None:
            x0[tg] = P[ph.start - f0:ph.end - f0 + 1, _P[ph.point]].mean(axis=0)
    for ph, v in zip(seg.distance, layout.distance_var):
        if v is not None:
            a, b = ph.points
            x0[v] = np.linalg.norm(P[ph.start - f0:ph.end - f0 + 1, _P[a]]
                                   - P[ph.start - f0:ph.end - f0 + 1, _P[b]], axis=-1).mean()
    return x0


def bounds(seg, layout):
    """Variable bounds: joint limits on the controls (widened to hold the key poses), forces."""
    lbx = np.full(layout.nx, -np.inf)
    ubx = np.full(layout.nx, np.inf)
    keys = [seg.q_start, seg.q_end] + [v for _, v in seg.interior_keys]
    lo = np.minimum(DOF_LOWER, np.min(keys, axis=0))
    hi = np.maximum(DOF_UPPER, np.max(keys, axis=0))
    for dofs, nc, B0, B1, B2, idx in layout.groups:
        free = idx[layout.free]
        lbx[free] = lo[dofs][None, :]
        ubx[free] = hi[dofs][None, :]
    b = layout.beta_idx[layout.beta_idx >= 0]
    lbx[b] = 0.0
    return lbx, ubx
