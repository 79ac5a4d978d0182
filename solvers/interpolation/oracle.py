"""Objective, constraints and derivatives of one segment's program, for IPOPT.

The :class:`Oracle` evaluates the per-frame functions of ``framemodel``
(mapped over the segment's frames, through zero-copy casadi buffers) once per
iterate ``x`` and serves everything IPOPT asks at that ``x``:

* ``f``: robust reprojection + torque + acceleration + prior + force terms, and
  the quadratic terms of soft key poses (``Settings.key_poses == "soft"``: the
  poses at the keyframes against the given ones) and of the force rate
  (``Settings.force_rate_weight``);
* ``g``: the root rows (units of ``m g``), the contact rows (units of 0.1 m,
  ``CONTACT_SCALE``), then the interior key poses (rad, m);
* ``grad_f``, ``jac_g``: exact, by the chain rule through the spline windows
  (``layout``);
* ``hess``: a Gauss-Newton Hessian of the Lagrangian: ``J^T W J`` of the
  image and torque terms and the quadratic terms exactly; the constraints'
  curvature is left out (measured, docs/design/interpolation.md: the exact
  root-row and torque curvature cost 10x per iteration for the same 13
  iterations; the contact rows' curvature, available as
  ``contact_curvature``, doubled the iterations of a flight segment).

Sparsity: the Jacobian and Hessian patterns are the structural non-zeros of
the per-frame Jacobians (a knee torque does not depend on an elbow angle)
pushed through each frame's window, fixed for the whole solve.
"""

import time
from functools import lru_cache

import numpy as np
from scipy.linalg.blas import dsyrk as _syrk

from .. import names
from ..skeleton.definition import N_DOFS
from . import framemodel
from .problem import G, prior_weights, torque_weights

__all__ = ["Oracle"]

_P = names.POINT_INDEX
N_D = N_DOFS
# contact row kinds
_POINT, _HEIGHT, _LINE, _DIST, _ABOVE, _ROLL, _BELOW = 0, 1, 2, 3, 4, 5, 6
# kinds whose rows also move a second point (cr_i2: its index)
_TWO_POINTS = (_DIST, _ROLL)
# contact rows are multiplied by this, so one tolerance (a fraction of m g for the root
# rows) reads as a tenth of it in metres for the contacts: 1e-3 -> 0.1 mm
CONTACT_SCALE = 10.0


class _Mapped:
    """A frame Function mapped over ``n`` frames, evaluated into fixed numpy buffers."""

    def __init__(self, fn, n, consts, cam, threads=False):
        # the constants (lengths, parameters, sole heights, mu, m g) are shared by all frames
        self.fn = framemodel.mapped(fn, n, range(1, 1 + len(consts)), threads)
        self.n = n
        self.b = framemodel.Buffered(self.fn)
        for i, c in enumerate(list(consts) + [cam], start=1):
            self.b.set(i, c)
        self.out = self.b.out

    def __call__(self, Z):
        self.b.args[0][:] = Z.ravel(order="F")
        self.b.trigger()
        return self.out

    def frames(self, i, rows, cols=1):
        """Output ``i`` (casadi shape rows x cols*n) as an array (n, rows, cols)."""
        return self.out[i].reshape(self.n, cols, rows).transpose(0, 2, 1)


def _window_mask(mask_z, lay, n_rows):
    """Structural non-zeros (n, rows, W) of a per-frame Jacobian pushed through the windows."""
    n = lay.n
    d = lay.w_dof                                        # (n, Wc)
    ctrl = np.zeros((n, n_rows, lay.W_ctrl), bool)
    for s in range(3):
        if mask_z.shape[1] <= s * N_D:
            break
        m = mask_z[:, s * N_D + d]                       # (rows, n, Wc)
        ctrl |= m.transpose(1, 0, 2) & (lay.w_b[s] != 0)[:, None, :]
    if mask_z.shape[1] > 3 * N_D:
        forces = np.broadcast_to(mask_z[:, lay.f_zloc][None], (n, n_rows, len(lay.f_zloc)))
    else:
        forces = np.zeros((n, n_rows, len(lay.f_zloc)), bool)
    return np.concatenate([ctrl, forces], axis=2) & (lay.win_x >= 0)[:, None, :]


LANDING_IMPACT_S = 0.1
# how firmly a segment's end force is drawn to its neighbour's at the shared keyframe
# (Segment.end_forces), relative to a frame pair of the force rate; measured on the OpenSim
# walk's full trial (rate 3): x1 10.9 %, x10 10.1 %, x100 10.0 % body weight, none 15.8 %
END_FORCE_WEIGHT = 10.0


@lru_cache(maxsize=None)
def point_hessian_function():
    """``framemodel.contact_hessian_function`` (``(q, lengths, lam[54]) -> d^2 (lam . vec(P))
    / dq^2``), built once per process through the disk cache of the frame Functions."""
    return framemodel._cached("point-hessian", lambda: {"H": framemodel.contact_hessian_function()})["H"]


class Oracle:
    """Everything IPOPT needs about one segment's program.

    Parameters
    ----------
    prob : ActorProblem
    seg : Segment
    layout : Layout
    physics : bool
        False: the torque term is off (the root rows are still computed).
    root_curvature : {"none", "root", "torque", "both"}
        Diagnostic: add the exact curvature of the root rows and/or of the
        torque term (slow; the default Gauss-Newton Hessian leaves it out).

    Attributes
    ----------
    rolling : set of (int, str)
        (segment frame, point) of the frames where a ground contact rolls off before
        a held key pose that holds it lifted (``GroundPhase.rolls_off``); the
        transcription bounds a rolling heel's force to 0 there.
    toe_roll : set of (int, str)
        (segment frame, ball) of the frames where a ball rolls up about its toe tip
        before a take-off (``problem.toe_roll_frames``, ``Settings.toe_roll_s``).
    """

    def __init__(self, prob, seg, layout, physics=True, root_curvature="none"):
        import scipy.sparse as sp
        self.sp = sp
        self.prob, self.seg, self.lay = prob, seg, layout
        s = prob.settings
        self.s = s
        n = seg.n
        self.n = n
        self.mg = prob.mass_kg * G
        ff = framemodel.frame_functions(layout.fixed_points)
        self.patterns = ff.patterns
        self.cam = np.stack([framemodel.camera_vector(seg.cam_R[t], seg.cam_t[t], seg.cam_f[t], seg.cam_c[t])
                             for t in range(n)], axis=1)
        self.consts = (prob.lengths, prob.params, prob.frame_soles(), s.mu, self.mg)
        self.V = _Mapped(ff.values, n, self.consts, self.cam)
        self.J = _Mapped(ff.jacobians, n, self.consts, self.cam, threads=True)
        self.uv = np.nan_to_num(seg.uv)                     # (n, 3, 18, 2)
        self.wobs = seg.w * (s.image_weight / s.noise_px ** 2)     # (n, 3, 18)
        self.w_torque = (s.torque_weight if physics else 0.0) / self.mg ** 2
        self.u_w = torque_weights(s)                        # (31,): the shoulders' factor
        # None where every torque weighs alike (a flier): the Hessian skips the scaling
        self.u_w_sqrt = np.sqrt(self.u_w) if np.any(self.u_w != 1.0) else None
        self.w_acc = s.accel_weight * layout.dt ** 4
        self.w_force = s.force_weight
        # a soft contact end pays this x (sole gap, m) x (the point's vertical force, m g).
        # A penalty, not a constraint row: as a row (gap x force <= eps) IPOPT declared
        # generated walks infeasible (complementarity rows have no constraint qualification)
        self.w_compl = s.soft_end_weight
        self.w_prior = prior_weights(s)                     # (37,)
        self.w_target = 1e-6
        self.q_prior = seg.key_interpolation()
        self.x_target0 = np.zeros(layout.nx - layout.n_ctrl - layout.n_force)
        # measured: the contact rows' curvature doubles the iterations of a flight segment
        self.contact_curvature = False
        # the residual curvature of the image term (its positive part): see _image_curvature;
        # transcription switches it on when the objective starts to rise
        self.image_curvature = False
        self._Hfk = None
        self._T0 = None
        self._zg = {}
        self._jc = None
        self._H = None
        self.root_curvature = root_curvature
        if root_curvature in ("both", "torque") and self.w_torque and self.u_w_sqrt is not None:
            # the compiled curvature weighs every torque alike
            raise ValueError("root_curvature 'torque' and 'both' need settings.shoulder_torque_factor 1")
        self.rolling = self._rolling_frames()
        self.toe_roll = self._toe_roll_frames()
        self._contact_rows()
        self._quadratic()
        self._patterns()
        self.cache_key = None
        self.cache = {}
        self.n_eval = {"values": 0, "jacobians": 0, "hessian": 0}
        self.t_eval = {"values": 0.0, "jacobians": 0.0, "hessian": 0.0}

    # -- contact rows ------------------------------------------------------------
    def _contact_rows(self):
        """Contact rows as arrays (rows after the 6 n root rows of g)."""
        seg, lay, n = self.seg, self.lay, self.n
        f0 = int(seg.frames[0])
        active = {}
        for i, ph in enumerate(seg.ground):
            for t in range(ph.start - f0, ph.end - f0 + 1):
                active[(t, ph.point)] = i
        rows = []   # (kind, t, point j, comp, phase i, phase i2 / point j2, fixed?)
        # hard key poses: the end frames' poses are constants, their contacts unenforceable
        lo_t, hi_t = (0, n - 1) if lay.soft else (1, n - 2)
        # a ball whose place is unknown: the heel-ball line leaves the place free along the
        # line, so at one frame of each double support the ball keeps all three coordinates
        # (one such frame: at two the rigid heel-ball distance makes the rows dependent).
        # Measured on the run of table 1 (hard key poses, places no keyframe fixes): the slide
        # 2.37 -> 0.50 mm, the ball no longer 12 mm off its place in double support; it
        # converges (21 iterations from the propagated start; an earlier measurement, before
        # that start, did not converge in 150).
        pinned = set()
        soft = self._soft_end_frames() | self.rolling
        compl = []
        for (t, point), i in sorted(active.items()):
            if not lo_t <= t <= hi_t:
                continue
            heel = "ankle" + point[3:]
            free_place = lay.ground_target[i] is not None
            if (t, point) in self.toe_roll:
                # a take-off's ball rolling up about its toe tip: the tip keeps the ball's
                # place (plus the reach) on the floor, the ball rises above its sole and does
                # not push there (the tip does)
                rows += [(_ROLL, t, _P[point], c, i, _P[heel], 0) for c in range(2)]
                rows.append((_ABOVE, t, _P[point], 2, i, -1, 0))
                rows.append((_BELOW, t, _P[point], 2, i, -1, 0))
                compl.append((t, _P[point], i, False))
            elif (t, point) in self.rolling and point.startswith("ankle"):
                # a heel rolling up about its ball before a key pose that holds it lifted
                # (problem.ROLL_LIFT_M): above the floor, not pushing there, and neither x
                # nor y held: the heel point is the ankle, a rigid foot from the ball, so it
                # moves forward as it rises (table 1's walk: 0.6-2 cm)
                rows.append((_ABOVE, t, _P[point], 2, i, -1, 0))
                compl.append((t, _P[point], i, True))
            elif point.startswith("toe") and (t, heel) in self.rolling:
                # the ball is the pivot: all three coordinates held (x and y, above the floor,
                # when it lifts too); on the heel-ball line alone it would slide along it
                if (t, point) in self.rolling:
                    rows += [(_POINT, t, _P[point], c, i, -1, 0) for c in range(2)]
                    rows.append((_ABOVE, t, _P[point], 2, i, -1, 0))
                    compl.append((t, _P[point], i, True))
                else:
                    rows += [(_POINT, t, _P[point], c, i, -1, 0) for c in range(3)]
            elif (t, point) in soft:
                # a soft end: the point keeps its place on the floor plane but may be above it,
                # where it may not push (the objective's soft_end_weight term): a labelled contact
                # that begins or ends a frame off.  Beside a held heel a ball keeps the heel-ball
                # line only (its x and y held too fix the foot's pitch: measured infeasible when
                # the two places came from different key poses)
                if point.startswith("toe") and (t, heel) in active and (t, heel) not in soft:
                    rows.append((_LINE, t, _P[point], 0, i, active[(t, heel)], 0))
                else:
                    rows += [(_POINT, t, _P[point], c, i, -1, 0) for c in range(2)]
                rows.append((_ABOVE, t, _P[point], 2, i, -1, 0))
                compl.append((t, _P[point], i, True))
            elif point.startswith("toe") and (t, heel) in active and free_place and i not in pinned:
                pinned.add(i)
                rows += [(_POINT, t, _P[point], c, i, -1, 0) for c in range(3)]
            elif point.startswith("toe") and (t, heel) in active:
                rows.append((_HEIGHT, t, _P[point], 2, i, -1, 0))
                rows.append((_LINE, t, _P[point], 0, i, active[(t, heel)], 0))
            else:
                rows += [(_POINT, t, _P[point], c, i, -1, 0) for c in range(3)]
        for i, ph in enumerate(seg.fixed):
            for t in range(max(ph.start - f0, lo_t), min(ph.end - f0, hi_t) + 1):
                rows += [(_POINT, t, _P[ph.point], c, i, -1, 1) for c in range(3)]
        for i, ph in enumerate(seg.distance):
            for t in range(max(ph.start - f0, lo_t), min(ph.end - f0, hi_t) + 1):
                rows.append((_DIST, t, _P[ph.points[0]], 0, i, _P[ph.points[1]], 0))
        # out of ground contact a sole stays above the floor (an inequality row)
        for point in names.FOOT_CONTACT_POINTS:
            for t in range(lo_t, hi_t + 1):
                if (t, point) not in active:
                    rows.append((_ABOVE, t, _P[point], 2, -1, -1, 0))
        R = np.array(rows, np.int64).reshape(-1, 7)
        self.cr_kind, self.cr_t, self.cr_j, self.cr_c, self.cr_i, self.cr_i2, self.cr_fixed = R.T
        self.n_contact = len(R)
        # the floor under each row's point: where its phase rests at a soft end (held key
        # poses may put it off the sole height: problem._rest_heights), else the sole height
        rest = [self._rest_height(i) for i in range(len(seg.ground))]
        self.sole_of_row = np.array([rest[i] if i >= 0 and k == _ABOVE else self.prob.sole_height(names.POINTS[j])
                                     for k, j, i in zip(self.cr_kind, self.cr_j, self.cr_i)])
        self.above_rows = np.flatnonzero(self.cr_kind == _ABOVE)
        # a rolling ball no higher than its toe tip's reach allows (the tip on the floor)
        self.below_rows = np.flatnonzero(self.cr_kind == _BELOW)
        reach = np.zeros(self.n_contact)
        roll = np.isin(self.cr_kind, (_ROLL, _BELOW))
        for r in np.flatnonzero(roll):
            side = names.POINTS[self.cr_j[r]][-2:]
            reach[r] = self.prob.tip_fraction * self.prob.lengths[names.BONE_INDEX["metatarsal" + side]]
        self.roll_reach = reach
        self.roll_sole = self.prob.sole["toe"]
        self.roll_floor = self.prob.toe_rest() - self.roll_sole
        self.roll_radius = np.sqrt(reach ** 2 + self.roll_sole ** 2)
        # where the tip stays: the place plus the reach along the foot's heading at the held
        # key pose that fixes the place (NaN: no key pose does; the tip then keeps the
        # reach along the heading of the moment, turning about the ball's place)
        self.roll_heading = np.full((self.n_contact, 2), np.nan)
        rolling_rows = np.flatnonzero(self.cr_kind == _ROLL)
        headings = {i: self._key_heading(self.seg.ground[i]) for i in set(self.cr_i[rolling_rows].tolist())}
        for r in rolling_rows:
            self.roll_heading[r] = headings[self.cr_i[r]]
        # soft ends' (frame, point) and the x indices of the point's friction-cone
        # coefficients there (a ball's with its toe tip's): its vertical force is m g x their sum
        self.compl_t = np.array([t for t, _, _, _ in compl], np.int64)
        self.compl_j = np.array([j for _, j, _, _ in compl], np.int64)
        self.compl_h = np.array([rest[i] for _, _, i, _ in compl], float)
        cols = []
        for t, j, _, with_tip in compl:
            point = names.POINTS[j]
            apply = [framemodel.APPLY_POINTS.index(point)]
            if with_tip:
                apply += [framemodel.APPLY_POINTS.index(tip) for tip, toe in framemodel.TIP_OF.items()
                          if toe == point]
            cols.append(np.concatenate([lay.beta_idx[t, a] for a in apply]))
        self.compl_beta = cols
        # interior key poses: q_d(t) = key, linear in the controls (rows after the contacts)
        kr, kc, kv, kq = [], [], [], []
        row = 0
        for t, qk in ([] if lay.soft else seg.interior_keys):
            for dofs, nc, B0, B1, B2, idx in lay.groups:
                for j, d in enumerate(dofs):
                    for k in range(1, nc - 1):
                        if B0[t, k] != 0:
                            kr.append(row)
                            kc.append(idx[k, j])
                            kv.append(B0[t, k])
                    kq.append((row, t, d, qk[d]))
                    row += 1
        self.n_key = row
        self.key_rows = np.array(kr, np.int64)
        self.key_cols = np.array(kc, np.int64)
        self.key_vals = np.array(kv, float)
        self.key_spec = kq
        self.ng = 6 * n + self.n_contact + self.n_key

    def _rest_height(self, i):
        """Height (m) segment ground phase ``i``'s point rests at: its held place's, else
        the sole height."""
        ph = self.seg.ground[i]
        if self.lay.ground_target[i] is None and ph.target is not None:
            return float(ph.target[2])
        return self.prob.sole_height(ph.point)

    def _rolling_frames(self):
        """(t, point) of the ``Settings.contact_roll_off_s`` before the last frame of each
        ground phase that rolls off (``GroundPhase.rolls_off``: it ends on a held key pose
        that holds its point lifted), at least one frame of the phase held."""
        seg, lay = self.seg, self.lay
        f0, f1 = int(seg.frames[0]), int(seg.frames[-1])
        k = max(1, int(np.ceil(self.s.contact_roll_off_s / lay.dt - 1e-9)))
        out = set()
        for ph in self.prob.ground:
            if ph.rolls_off and ph.end >= f0 and ph.start <= f1:
                m = min(k, (ph.end - ph.start) // 2)
                out.update((f - f0, ph.point) for f in range(ph.end - m, ph.end) if f0 <= f <= f1)
        return out

    def _key_heading(self, ph):
        """Unit heading (2,) of ``ph``'s foot at the last held key pose inside the phase, or
        NaN when its place is unknown or no key pose is inside."""
        from ..skeleton import forward_kinematics
        prob = self.prob
        if ph.target is None:
            return np.full(2, np.nan)
        inside = [k for k, f in enumerate(prob.key_frames) if ph.start <= int(f) <= ph.end]
        if not inside:
            return np.full(2, np.nan)
        X = forward_kinematics(prob.key_q[inside[-1]][None], prob.lengths)[0]
        v = (X[_P[ph.point]] - X[_P["ankle" + ph.point[3:]]])[:2]
        n = np.linalg.norm(v)
        return v / n if n > 1e-9 else np.full(2, np.nan)

    def _toe_roll_frames(self):
        """(t, point) of the segment's frames where a ball rolls about its toe tip
        (``problem.toe_roll_frames``)."""
        f0, f1 = int(self.seg.frames[0]), int(self.seg.frames[-1])
        return {(f - f0, point) for point, frames in self.prob.toe_roll().items()
                for f in frames if f0 <= f <= f1}

    def _soft_end_frames(self):
        """(t, point) of the first and last frames of ground phases, ``Settings.soft_ends_s()``
        long (at least one frame of the phase stays held).

        The phases are the whole clip's: a phase that ends at this segment's last frame (a
        keyframe) softens the frames before it.  Only weight transfers: a take-off or a landing
        (no other contact on the far side of the end) keeps its ends held (measured: soft, the
        jump of table 1 went from 2.97 to 3.24 cm).
        """
        seg, lay, prob = self.seg, self.lay, self.prob
        width = self.s.soft_ends_s()
        out = set()
        if width <= 0:
            return out
        f0, f1 = int(seg.frames[0]), int(seg.frames[-1])
        first, last = int(prob.frames[0]), int(prob.frames[-1])
        k = max(1, int(np.ceil(width / lay.dt - 1e-9)))
        touching = prob.touching()
        for ph in prob.ground:
            if ph.end < f0 or ph.start > f1:
                continue
            m = min(k, (ph.end - ph.start) // 2)
            if m < 1:
                continue
            if first < ph.start and f0 <= ph.start and touching[prob.index(ph.start) - 1]:
                out.update((f - f0, ph.point) for f in range(ph.start, ph.start + m) if f <= f1)
            if ph.end < last and ph.end <= f1 and touching[prob.index(ph.end) + 1]:
                out.update((f - f0, ph.point) for f in range(ph.end - m + 1, ph.end + 1) if f >= f0)
        return out

    def targets(self, x):
        """Contact places (ground, fixed) and distances, knowns and unknowns."""
        seg, lay = self.seg, self.lay
        g = []
        for ph, tg in zip(seg.ground, lay.ground_target):
            h = self.prob.sole_height(ph.point)
            g.append(np.array([x[tg[0]], x[tg[1]], h]) if tg is not None else np.asarray(ph.target, float))
        f = [x[tg] if tg is not None else np.asarray(ph.target, float)
             for ph, tg in zip(seg.fixed, lay.fixed_target)]
        d = [x[v] if v is not None else ph.length for ph, v in zip(seg.distance, lay.distance_var)]
        return g, f, d

    def _target_rows(self, x):
        """Per contact row: its target (R, 3), the other target of a line row (R, 3), distance."""
        gt, ft, dl = self.targets(x)
        G_ = np.array(gt).reshape(-1, 3)
        F_ = np.array(ft).reshape(-1, 3)
        D_ = np.array(dl, float).reshape(-1)
        T = np.zeros((self.n_contact, 3))
        T2 = np.zeros((self.n_contact, 3))
        L = np.zeros(self.n_contact)
        g_rows = (self.cr_fixed == 0) & (self.cr_kind != _DIST)
        if len(G_):
            T[g_rows] = G_[self.cr_i[g_rows]]
            line = self.cr_kind == _LINE
            T2[line] = G_[self.cr_i2[line]]
        f_rows = self.cr_fixed == 1
        if len(F_):
            T[f_rows] = F_[self.cr_i[f_rows]]
        dist = self.cr_kind == _DIST
        if len(D_):
            L[dist] = D_[self.cr_i[dist]]
        return T, T2, L

    def _contact_rows_at(self, x, c):
        """``_contact_values_and_weights`` at the cached evaluation ``c`` of ``x``, kept in it
        (``g`` and ``jacobian`` both want them; ``evaluate`` drops them with the points)."""
        if "contact" not in c:
            c["contact"] = self._contact_values_and_weights(x, c["P"])
        return c["contact"]

    def _contact_values_and_weights(self, x, P):
        """Values (R,) and the weights (R, 3) on the row's point (and (R, 3) on a second point)."""
        T, T2, L = self._target_rows(x)
        t, j, c, k = self.cr_t, self.cr_j, self.cr_c, self.cr_kind
        p = P[t, j]
        val = np.zeros(self.n_contact)
        w1 = np.zeros((self.n_contact, 3))
        w2 = np.zeros((self.n_contact, 3))
        m = k == _POINT
        val[m] = p[m, c[m]] - T[m, c[m]]
        w1[m, c[m]] = 1.0
        m = k == _HEIGHT
        val[m] = p[m, 2] - T[m, 2]
        w1[m, 2] = 1.0
        m = k == _ABOVE
        val[m] = p[m, 2] - self.sole_of_row[m]
        w1[m, 2] = 1.0
        m = k == _LINE
        if m.any():
            # d: from the heel's place (T2) to the ball's (T); e: from the heel's place to the point
            d = T[m, :2] - T2[m, :2]
            e = p[m, :2] - T2[m, :2]
            nd = np.maximum(np.linalg.norm(d, axis=1), 1e-6)
            val[m] = (d[:, 0] * e[:, 1] - d[:, 1] * e[:, 0]) / nd
            w1[m, 0] = -d[:, 1] / nd
            w1[m, 1] = d[:, 0] / nd
        m = k == _BELOW
        val[m] = p[m, 2] - self.roll_floor - framemodel.ROLL_TOP * self.roll_radius[m]
        w1[m, 2] = 1.0
        m = k == _ROLL
        if m.any():
            # ball b, heel a: b_c + (sqrt(r^2 - z^2) - reach) hd_c = place_c, hd = unit((b - a)_xy)
            # tip_c = b_c + now hd_c (hd = unit((b - a)_xy), ball b, heel a) on its place:
            # T_c + reach H_c, H the key pose's heading (or hd itself where there is none)
            reach, radius = self.roll_reach[m], self.roll_radius[m]
            # the ball's height above the floor its tip keeps to (framemodel.tip_position)
            lift, slope = framemodel.ball_lift(p[m, 2] - self.roll_floor - self.roll_sole)
            z = self.roll_sole + lift
            slope = np.where(z < framemodel.ROLL_CAP * radius, slope, 0.0)
            z = np.minimum(z, framemodel.ROLL_CAP * radius)
            now = np.sqrt(radius ** 2 - z ** 2)
            v = p[m, :2] - P[t[m], self.cr_i2[m], :2]
            nv = np.maximum(np.linalg.norm(v, axis=1), 1e-9)
            hd = v / nv[:, None]
            cm = c[m]
            rows_ = np.arange(len(cm))
            hc = hd[rows_, cm]
            H = self.roll_heading[m]
            turning = np.isnan(H[:, 0])
            Hc = np.where(turning, hc, H[rows_, cm])
            lever = np.where(turning, now - reach, now)
            val[m] = p[m, cm] + now * hc - reach * Hc - T[m, cm]
            # d hd_c / d v = (e_c - hd_c hd) / |v|
            dh = (np.eye(2)[cm] - hc[:, None] * hd) / nv[:, None]
            wb = np.zeros((len(cm), 3))
            wb[rows_, cm] = 1.0
            wb[:, :2] += lever[:, None] * dh
            wb[:, 2] = -hc * slope * z / np.maximum(now, 1e-9)
            w1[m] = wb
            w2[m, :2] = -lever[:, None] * dh
        m = k == _DIST
        if m.any():
            v = p[m] - P[t[m], self.cr_i2[m]]
            nv = np.maximum(np.linalg.norm(v, axis=1), 1e-9)
            val[m] = nv - L[m]
            w1[m] = v / nv[:, None]
            w2[m] = -v / nv[:, None]
        return val, w1, w2

    # -- fixed sparsity ---------------------------------------------------------------
    def _quadratic(self):
        """Constant Hessian of the acceleration, prior, force and target terms."""
        sp = self.sp
        lay = self.lay
        rows, cols, vals = [], [], []
        for dofs, nc, B0, B1, B2, idx in lay.groups:
            A2, A0 = B2[:, lay.free], B0[:, lay.free]
            H_acc, H_prior = 2 * self.w_acc * (A2.T @ A2), 2 * (A0.T @ A0)
            free = idx[lay.free]
            for d in range(len(dofs)):
                r, c = np.meshgrid(free[:, d], free[:, d], indexing="ij")
                rows.append(r.ravel())
                cols.append(c.ravel())
                vals.append((H_acc + self.w_prior[dofs[d]] * H_prior).ravel())
        force = np.arange(lay.n_ctrl, lay.n_ctrl + lay.n_force)
        targets = np.arange(lay.n_ctrl + lay.n_force, lay.nx)
        rows += [force, targets]
        cols += [force, targets]
        vals += [np.full(len(force), 2 * self.w_force), np.full(len(targets), 2 * self.w_target)]
        H = sp.coo_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                          shape=(lay.nx, lay.nx)).tocsc()
        self._key_prior()
        self._force_rate()
        for A, Wm, _ in self._linear_terms():
            H = H + (2.0 * (A.T @ (Wm @ A))).tocsc()
        # The per-dof blocks are dense products of B-spline bases whose supports mostly do
        # not overlap: their exact zeros, left in the pattern, made MUMPS couple every
        # control of a dof across the segment (measured: linear solves 2.3-3.8x slower).
        H.eliminate_zeros()
        self.H_const = H.tocoo()

    def reweight(self, settings):
        """Pull to the key poses' interpolation with ``settings``' weights (``prior_weights``)
        and smooth with its ``accel_weight`` from now on: the value, gradient and constant
        Hessian.  False, and nothing changed, when the constant Hessian's pattern would
        change (a weight of zero)."""
        old = self.H_const, self.w_prior, self.w_acc, self.s
        self.w_prior = prior_weights(settings)
        self.w_acc = settings.accel_weight * self.lay.dt ** 4
        self._quadratic()
        H = self.H_const
        if not (H.nnz == old[0].nnz and np.array_equal(H.row, old[0].row)
                and np.array_equal(H.col, old[0].col)):
            self.H_const, self.w_prior, self.w_acc, self.s = old
            return False
        self.s = settings
        self.hc_val = H.data[H.row <= H.col]
        return True

    def _key_prior(self):
        """Soft key poses: ``(A x - b)^T W (A x - b)``, the poses at the keyframes
        (``A x``, linear in the controls) against the keyframe stage's (``b``)."""
        seg, lay = self.seg, self.lay
        self.key_A = self.key_W = self.key_b = None
        if not lay.soft or not seg.key_prior:
            return
        rows, cols, vals = [], [], []
        b = np.empty(len(seg.key_prior) * N_D)
        blocks = []
        for k, (t, qk, Wk) in enumerate(seg.key_prior):
            b[k * N_D:(k + 1) * N_D] = qk
            blocks.append(Wk)
            for dofs, nc, B0, B1, B2, idx in lay.groups:
                nz = np.flatnonzero(B0[t])
                for j, d in enumerate(dofs):
                    rows += [k * N_D + d] * len(nz)
                    cols += idx[nz, j].tolist()
                    vals += B0[t, nz].tolist()
        sp = self.sp
        self.key_A = sp.csr_matrix((vals, (rows, cols)), shape=(len(b), lay.nx))
        self.key_W = sp.block_diag(blocks, format="csr")
        self.key_b = b

    def _force_rate(self):
        """``force_rate_weight`` x the integral of |dF/dt|^2 over the segment, F the total
        contact force in units of m g (sum over frames of |F(t+1) - F(t)|^2 / dt): the
        ground does not change its push on the body by body weights from one frame to the
        next (the spikes at heel strikes and lifts); as an integral it means the same at
        any frame rate."""
        lay, n = self.lay, self.n
        self.rate_A = None
        w = float(self.s.force_rate_weight)       # decided per actor by build_problem
        if not w or n < 2 or not lay.n_force:
            return
        D = framemodel.friction_basis(self.s.mu)               # (3, N_BASIS)
        rows, cols, vals = [], [], []

        def total_force(t, r0, sign, side=None):
            """Rows r0..r0+2 += sign x the total contact force at frame t (units of m g);
            with ``side`` ("L" / "R") that foot's points only."""
            for k, point in enumerate(framemodel.APPLY_POINTS):
                if lay.beta_idx[t, k, 0] < 0 or (side is not None and not point.endswith("." + side)):
                    continue
                for c in range(3):
                    rows.extend([r0 + c] * framemodel.N_BASIS)
                    cols.extend(lay.beta_idx[t, k].tolist())
                    vals.extend((sign * D[c]).tolist())
            if side is not None:
                return
            for j in range(len(lay.fixed_points)):
                if lay.ffix_idx[t, j, 0] < 0:
                    continue
                rows.extend(r0 + c for c in range(3))
                cols.extend(lay.ffix_idx[t, j].tolist())
                vals.extend([sign] * 3)

        for t in range(n):
            for sign, r0 in ((1.0, 3 * (t - 1)), (-1.0, 3 * t)):
                if 0 <= r0 // 3 < n - 1:
                    total_force(t, r0, sign)
        # a segment's end drawn to the force its neighbour has at the shared keyframe
        # (Segment.end_forces): rows 3 (n - 1) .. after the frame pairs
        ends = [(t, np.asarray(F, float)) for t, F in ((0, self.seg.end_forces[0]),
                                                         (n - 1, self.seg.end_forces[1]))
                if F is not None]
        m = 3 * (n - 1)
        for e, (t, F) in enumerate(ends):
            total_force(t, m + 3 * e, 1.0)
        m_all = m + 3 * len(ends)
        # each foot's own rate (Settings.foot_force_rate_share): rows m_all + 6 pair + 3 foot,
        # or the load could jump between the feet, and from heel to ball, at no cost
        share = float(self.s.foot_force_rate_share)
        if share > 0:
            for t in range(n):
                for sign, pair in ((1.0, t - 1), (-1.0, t)):
                    if 0 <= pair < n - 1:
                        for f, side in enumerate("LR"):
                            total_force(t, m_all + 6 * pair + 3 * f, sign, side)
        n_feet = 6 * (n - 1) if share > 0 else 0
        self.rate_A = self.sp.csr_matrix((vals, (rows, cols)), shape=(m_all + n_feet, lay.nx))
        # a landing is an impulse and a take-off ends the push: no rate across a flight's ends
        # (with the rate there the jumps' landings were spread out and the joint error rose)
        touching = np.array([(lay.beta_idx[t, :, 0] >= 0).any() or
                             (len(lay.fixed_points) > 0 and (lay.ffix_idx[t, :, 0] >= 0).any())
                             for t in range(n)])
        pair_w = np.where(touching[:-1] == touching[1:], w / lay.dt, 0.0)
        # the impact of a landing lasts a few frames more (the legs absorb it)
        free = int(np.ceil(LANDING_IMPACT_S / lay.dt))
        for t in range(1, n):
            if touching[t] and not touching[t - 1]:
                pair_w[t:t + free] = 0.0
        # an end takes END_FORCE_WEIGHT x the weight of the frame pair beside it (none across a
        # flight's end or in a landing's impact), and only where it touches
        end_w = [END_FORCE_WEIGHT * (pair_w[0] if t == 0 else pair_w[n - 2]) if touching[t] else 0.0
                 for t, _ in ends]
        foot_w = np.repeat(share * pair_w, 6) if n_feet else np.zeros(0)
        self.rate_W = self.sp.diags(np.concatenate([np.repeat(np.concatenate([pair_w, end_w]), 3), foot_w]),
                                    format="csr")
        self.rate_b = np.concatenate([np.zeros(m)] + [F for _, F in ends] + [np.zeros(n_feet)])

    def _linear_terms(self):
        """The quadratic terms ``(A x - b)^T W (A x - b)`` as (A, W, b)."""
        out = []
        if self.key_A is not None:
            out.append((self.key_A, self.key_W, self.key_b))
        if self.rate_A is not None:
            out.append((self.rate_A, self.rate_W, self.rate_b))
        return out

    def key_prior_value(self, x):
        """Value of the key-pose prior and force-rate terms and their gradient (nx,)."""
        f, g = 0.0, None
        for A, Wm, b in self._linear_terms():
            r = A @ x - b
            Wr = Wm @ r
            f += float(r @ Wr)
            g = 2.0 * (A.T @ Wr) if g is None else g + 2.0 * (A.T @ Wr)
        return f, g

    @staticmethod
    def _pattern(shape, parts):
        """The CSC pattern (sorted indices, unit data) of the entries of ``parts``, a list of
        (rows, cols) arrays, and for each part the index of every entry in the pattern's data.

        One sort of the entries' column-major keys gives both (measured on a 20-frame
        segment's Hessian, 120 000 entries: 3.2 ms against 5.8 for a COO-to-CSC conversion
        and a search of each part).
        """
        import scipy.sparse as sp
        nr, nc = shape
        keys = np.concatenate([np.asarray(c, np.int64) * nr + np.asarray(r, np.int64) for r, c in parts])
        uniq, inv = np.unique(keys, return_inverse=True)
        col = uniq // nr
        indptr = np.searchsorted(col, np.arange(nc + 1))
        S = sp.csc_matrix((np.ones(len(uniq)), uniq - col * nr, indptr), shape=shape)
        ends = np.cumsum([len(r) for r, _ in parts])
        return S, np.split(inv.reshape(-1), ends[:-1])

    def _patterns(self):
        lay, n = self.lay, self.n
        W = lay.win_x.shape[1]
        pat = self.patterns
        # -- Jacobian: root rows on the structural window entries
        root_mask = _window_mask(pat["J_root"], lay, 6)              # (n, 6, W)
        t_idx, r_idx, a_idx = np.nonzero(root_mask)
        self.jr_t, self.jr_r, self.jr_a = t_idx, r_idx, a_idx
        jr_rows = 6 * t_idx + r_idx
        jr_cols = lay.win_x[t_idx, a_idx]
        # -- contact rows: controls moving the row's point(s), plus its unknown target
        JPmask = pat["J_P"]                                          # (54, 37)
        pm = _window_mask(JPmask, lay, 54)[:, :, :lay.W_ctrl]        # (n, 54, Wc)
        pmask_point = pm.reshape(n, 18, 3, lay.W_ctrl).any(axis=2)   # (n, 18, Wc)
        cmask = pmask_point[self.cr_t, self.cr_j]
        dist = np.isin(self.cr_kind, _TWO_POINTS)
        if dist.any():
            cmask[dist] |= pmask_point[self.cr_t[dist], self.cr_i2[dist]]
        ck, ca_ = np.nonzero(cmask)
        self.jc_k, self.jc_a = ck, ca_
        jc_rows = 6 * n + ck
        jc_cols = lay.w_x[self.cr_t[ck], ca_]
        self._target_entries()
        k0 = 6 * n + self.n_contact
        self.J_sp, (self.jr_pos, self.jc_pos, self.jt_pos, self.jk_pos) = self._pattern(
            (self.ng, lay.nx), [(jr_rows, jr_cols), (jc_rows, jc_cols), (6 * n + self.jt_k, self.jt_x),
                                (k0 + self.key_rows, self.key_cols)])
        # -- Hessian: per frame, window pairs coupled by the torque or image/contact terms
        if self.root_curvature != "none":
            pair = np.broadcast_to((lay.win_x >= 0)[:, :, None] & (lay.win_x >= 0)[:, None, :], (n, W, W))
        else:
            um = _window_mask(pat["J_u"], lay, 31).astype(np.float32)        # (n, 31, W)
            pair = np.matmul(um.transpose(0, 2, 1), um) > 0
            pmf = pm.astype(np.float32)
            pair[:, :lay.W_ctrl, :lay.W_ctrl] |= np.matmul(pmf.transpose(0, 2, 1), pmf) > 0
        xa = lay.win_x[:, :, None]
        xb = lay.win_x[:, None, :]
        pair = pair & (xa >= 0) & (xb >= 0) & (xa <= xb)
        ht, ha, hb = np.nonzero(pair)
        self.h_t, self.h_a, self.h_b = ht, ha, hb
        # the same entries as flat indices into the C-ordered (n, W, W), in its upper
        # triangle (the torque term's syrk writes that one): one take, no 3-index gather
        self.h_flat = (ht * W + np.minimum(ha, hb)) * W + np.maximum(ha, hb)
        # the entries between two controls: their dofs' entry in a frame's (37, 37) q-space
        # matrix and the product of their basis values
        Wc = lay.W_ctrl
        self.h_ctrl = np.flatnonzero((ha < Wc) & (hb < Wc))
        tc, ac, bc = ht[self.h_ctrl], ha[self.h_ctrl], hb[self.h_ctrl]
        self.hq_flat = (tc * N_D + lay.w_dof[tc, ac]) * N_D + lay.w_dof[tc, bc]
        self.hq_coef = lay.w_b[0][tc, ac] * lay.w_b[0][tc, bc]
        hr = lay.win_x[ht, ha]
        hc = lay.win_x[ht, hb]
        Hc = self.H_const
        up = Hc.row <= Hc.col
        # contact targets couple with themselves in the constant part only
        self.H_sp, (self.h_pos, self.hc_pos) = self._pattern(
            (lay.nx, lay.nx), [(hr, hc), (Hc.row[up], Hc.col[up])])
        self.hc_val = Hc.data[up]

    def _target_entries(self):
        """Jacobian entries of contact rows with respect to unknown targets: (row k, x col, code)."""
        lay = self.lay
        ks, xs, codes = [], [], []
        for k in range(self.n_contact):
            kind, fixed, i, i2, c = self.cr_kind[k], self.cr_fixed[k], self.cr_i[k], self.cr_i2[k], self.cr_c[k]
            if kind in (_POINT, _ROLL):
                tg = (lay.fixed_target if fixed else lay.ground_target)[i]
                if tg is not None and c < len(tg):
                    ks.append(k); xs.append(tg[c]); codes.append(0)
            elif kind == _LINE:
                for which, ph in ((1, i), (2, i2)):
                    tg = lay.ground_target[ph]
                    if tg is not None:
                        ks += [k, k]; xs += [tg[0], tg[1]]; codes += [10 * which, 10 * which + 1]
            elif kind == _DIST:
                v = lay.distance_var[i]
                if v is not None:
                    ks.append(k); xs.append(v); codes.append(0)
        self.jt_k = np.array(ks, np.int64)
        self.jt_x = np.array(xs, np.int64)
        self.jt_code = np.array(codes, np.int64)

    # -- evaluation ---------------------------------------------------------------------
    def local(self, x):
        """Per-frame local vectors z (nz, n) and the trajectories (3, n, 37)."""
        lay, n = self.lay, self.n
        Q = lay.trajectories(x, self.seg.q_start, self.seg.q_end)
        Z = np.zeros((lay.nz, n))
        Z[:N_D] = Q[0].T
        Z[N_D:2 * N_D] = Q[1].T
        Z[2 * N_D:3 * N_D] = Q[2].T
        fx = lay.f_x
        Z[lay.f_zloc] = np.where(fx >= 0, x[np.maximum(fx, 0)], 0.0).T
        return Z, Q

    def evaluate(self, x, derivatives=False):
        """Values (and Jacobians) at ``x``, cached until ``x`` changes."""
        key = x.tobytes()
        if self.cache_key != key:
            self.cache_key = key
            self.cache = {}
        c = self.cache
        if ("J_u" in c) or (not derivatives and "u" in c):
            return c
        Z, Q = self.local(x)
        t0 = time.perf_counter()
        M = self.J if derivatives else self.V
        M(Z)
        name = "jacobians" if derivatives else "values"
        self.n_eval[name] += 1
        self.t_eval[name] += time.perf_counter() - t0
        n, nz = self.n, self.lay.nz
        c["Z"], c["Q"] = Z, Q
        c.pop("contact", None)
        c["proj"] = M.out[0].reshape(n, 18, 2)
        c["u"] = M.out[1].reshape(n, 31)
        c["root"] = M.out[2].reshape(n, 6)
        c["P"] = M.out[3].reshape(n, 18, 3)
        if derivatives:
            c["J_proj"] = M.frames(4, 36, N_D)
            c["J_u"] = M.frames(5, 31, nz)
            c["J_root"] = M.frames(6, 6, nz)
            c["J_P"] = M.frames(7, 54, N_D)
        self._image_terms(c)
        return c

    def _image_terms(self, c):
        r = c["proj"][:, None] - self.uv                     # (n, 3, 18, 2)
        e2 = np.sum(r * r, axis=-1)
        s2 = self.s.robust_scale_px ** 2
        if self.s.robust == "cauchy":
            rho = s2 * np.log1p(e2 / s2)
            d1 = 1.0 / (1.0 + e2 / s2)
        elif self.s.robust == "geman_mcclure":
            rho = s2 * e2 / (s2 + e2)
            d1 = s2 * s2 / (s2 + e2) ** 2
        else:
            rho, d1 = e2, np.ones_like(e2)
        c["img_f"] = float(np.sum(self.wobs * rho))
        wd = self.wobs * d1
        c["img_g"] = 2.0 * np.sum(wd[..., None] * r, axis=1)     # (n, 18, 2)  d f / d proj
        c["img_w"] = 2.0 * np.sum(wd, axis=1)                    # (n, 18) Gauss-Newton weights

    # -- chain rule through the windows ----------------------------------------------------
    def _q_window_map(self):
        """Per frame the matrix ``dq/dx`` of the controls (n, 37, W_ctrl), built once: for
        the whole-window products of the diagnostic exact-curvature Hessian (the solves'
        Hessian and Jacobians gather instead)."""
        if self._T0 is None:
            lay, n = self.lay, self.n
            T0 = np.zeros((n, N_D, lay.W_ctrl))
            T0[np.arange(n)[:, None], lay.w_dof, np.arange(lay.W_ctrl)[None, :]] = lay.w_b[0]
            self._T0 = T0
        return self._T0

    def _z_to_window(self, Jz):
        """(n, m, nz) -> (n, m, W).

        A control column is its dof's value, rate and acceleration columns of ``Jz``
        times the basis there: three gathers, not a product with the mostly zero
        dz/dx (measured on a 20-frame segment's torque Jacobian, 31 rows: 1.27 against
        2.11 ms).  The frame maps' Jacobians are transposed views of (n, nz, m)
        buffers; they are read in place.
        """
        n, m, nz = Jz.shape
        raw = Jz.transpose(0, 2, 1)
        inplace = raw.flags.c_contiguous
        flat = raw.reshape(-1) if inplace else np.ascontiguousarray(Jz).reshape(-1)
        key = (m, inplace)
        idx = self._zg.get(key)
        if idx is None:
            lay = self.lay
            t = np.arange(n)[:, None, None]
            r = np.arange(m)[None, :, None]

            def at(z):
                return (t * nz + z) * m + r if inplace else (t * m + r) * nz + z
            idx = self._zg[key] = ([at(s * N_D + lay.w_dof[:, None, :]) for s in range(3)],
                                   at(np.asarray(lay.f_zloc)[None, None, :]))
        ctrl, force = idx
        Wc = self.lay.W_ctrl
        wb = self.lay.w_b
        out = np.empty((n, m, Wc + force.shape[2]))
        o = out[:, :, :Wc]
        np.multiply(flat.take(ctrl[0]), wb[0][:, None, :], out=o)
        o += flat.take(ctrl[1]) * wb[1][:, None, :]
        o += flat.take(ctrl[2]) * wb[2][:, None, :]
        out[:, :, Wc:] = flat.take(force)
        return out

    def _q_to_window(self, Jq):
        """(n, m, 37) with respect to q -> (n, m, W_ctrl)."""
        return np.matmul(Jq, self._q_window_map())

    def _zz_to_window(self, Hz):
        """(n, nz, nz) -> (n, W, W)."""
        lay, n = self.lay, self.n
        W = lay.win_x.shape[1]
        T = np.zeros((n, lay.nz, W))
        rows = np.arange(n)[:, None]
        cols = np.arange(lay.W_ctrl)[None, :]
        for s in range(3):
            T[rows, s * N_D + lay.w_dof, cols] = lay.w_b[s]
        for j, zl in enumerate(lay.f_zloc):
            T[:, zl, lay.W_ctrl + j] = 1.0
        return np.matmul(T.transpose(0, 2, 1), np.matmul(Hz, T))

    # -- the program's functions -----------------------------------------------------------
    def f(self, x):
        c = self.evaluate(x)
        lay = self.lay
        Q = c["Q"]
        forces = x[lay.n_ctrl:lay.n_ctrl + lay.n_force]
        dx = x[lay.n_ctrl + lay.n_force:] - self.x_target0
        return (c["img_f"] + self.w_torque * float(np.sum(c["u"] ** 2 * self.u_w)) + self._compl_value(x, c)
                + self.w_acc * float(np.sum(Q[2] ** 2))
                + float(np.sum(self.w_prior * (Q[0] - self.q_prior) ** 2))
                + self.w_force * float(forces @ forces) + self.w_target * float(dx @ dx)
                + self.key_prior_value(x)[0])

    def _compl_parts(self, x, c):
        """Soft ends: sole gaps (m) and vertical forces (m g), per (frame, point)."""
        gap = c["P"][self.compl_t, self.compl_j, 2] - self.compl_h
        force = np.array([x[cols].sum() for cols in self.compl_beta])
        return gap, force

    def _compl_value(self, x, c):
        if not len(self.compl_t):
            return 0.0
        gap, force = self._compl_parts(x, c)
        return self.w_compl * float(gap @ force)

    def g(self, x):
        c = self.evaluate(x)
        out = np.empty(self.ng)
        out[:6 * self.n] = c["root"].ravel()
        if self.n_contact:
            out[6 * self.n:6 * self.n + self.n_contact] = CONTACT_SCALE * self._contact_rows_at(x, c)[0]
        if self.n_key:
            q = c["Q"][0]
            k0 = 6 * self.n + self.n_contact
            for row, t, d, qk in self.key_spec:
                out[k0 + row] = q[t, d] - qk
        return out

    def grad_f(self, x):
        """The objective and its gradient (nx,)."""
        grad = self.gradient(x)
        return self.f(x), grad

    def gradient(self, x):
        """The objective's gradient (nx,) alone (IPOPT never asks ``grad_f``'s value)."""
        c = self.evaluate(x, True)
        lay, n = self.lay, self.n
        gz = np.zeros((n, 1, lay.nz))
        gz[:, 0, :N_D] = np.einsum("ti,tij->tj", c["img_g"].reshape(n, 36), c["J_proj"])
        if self.w_torque:
            gz[:, 0, :] += 2.0 * self.w_torque * np.einsum("ti,tij->tj", c["u"] * self.u_w, c["J_u"])
        soft = len(self.compl_t) > 0
        if soft:
            gap, force = self._compl_parts(x, c)
            np.add.at(gz[:, 0, :N_D], self.compl_t, self.w_compl * force[:, None]
                      * c["J_P"][self.compl_t, 3 * self.compl_j + 2])
        gw = self._z_to_window(gz)[:, 0, :]
        grad = np.zeros(lay.nx)
        m = lay.win_x >= 0
        np.add.at(grad, lay.win_x[m], gw[m])
        if soft:
            for cols, g_ in zip(self.compl_beta, gap):
                grad[cols] += self.w_compl * g_
        Q = c["Q"]
        for dofs, nc, B0, B1, B2, idx in lay.groups:
            gC = (2 * self.w_acc * (B2.T @ Q[2][:, dofs])
                  + 2 * (B0.T @ ((Q[0][:, dofs] - self.q_prior[:, dofs]) * self.w_prior[dofs])))
            grad[idx[lay.free].ravel()] += gC[lay.free].ravel()
        gk = self.key_prior_value(x)[1]
        if gk is not None:
            grad += gk
        fs = slice(lay.n_ctrl, lay.n_ctrl + lay.n_force)
        grad[fs] += 2 * self.w_force * x[fs]
        ts = slice(lay.n_ctrl + lay.n_force, lay.nx)
        grad[ts] += 2 * self.w_target * (x[ts] - self.x_target0)
        return grad

    def jac_g(self, x):
        """The constraints and their Jacobian's non-zeros (``J_sp`` pattern)."""
        data = self.jacobian(x)
        return self.g(x), data

    def jacobian(self, x):
        """The constraints' Jacobian non-zeros (``J_sp`` pattern) alone (IPOPT never asks
        ``jac_g``'s value)."""
        c = self.evaluate(x, True)
        data = np.zeros(self.J_sp.nnz)
        Jw = self._z_to_window(c["J_root"])                       # (n, 6, W)
        data[self.jr_pos] = Jw[self.jr_t, self.jr_r, self.jr_a]
        if self.n_contact:
            val, w1, w2 = self._contact_rows_at(x, c)
            # an entry's point moves with its control as J_P's column of the control's dof
            # times the basis: gathered per entry, not the whole windows (measured on a
            # 20-frame segment: 1.3 ms for those)
            JP = c["J_P"]
            k = self.jc_k
            t, d, b0, rows, dist, rows2 = self._contact_entries()
            vals = np.einsum("ei,ei->e", w1[k], JP[t[:, None], rows, d[:, None]])
            if len(dist):
                vals[dist] += np.einsum("ei,ei->e", w2[k[dist]],
                                        JP[t[dist, None], rows2, d[dist, None]])
            data[self.jc_pos] = CONTACT_SCALE * b0 * vals
            if len(self.jt_k):
                data[self.jt_pos] = CONTACT_SCALE * self._target_derivatives(x, c["P"])
        if self.n_key:
            data[self.jk_pos] = self.key_vals
        return data

    def _contact_entries(self):
        """Per contact Jacobian entry: its frame, the dof and basis value of its control,
        its point's three rows of ``J_P``; the distance rows' entries and their second
        point's rows."""
        if self._jc is None:
            k, a = self.jc_k, self.jc_a
            t = self.cr_t[k]
            xyz = np.arange(3)[None, :]
            dist = np.flatnonzero(np.isin(self.cr_kind[k], _TWO_POINTS))
            self._jc = (t, self.lay.w_dof[t, a], self.lay.w_b[0][t, a], 3 * self.cr_j[k][:, None] + xyz,
                        dist, 3 * self.cr_i2[k[dist]][:, None] + xyz)
        return self._jc

    def _target_derivatives(self, x, P):
        T, T2, L = self._target_rows(x)
        out = np.empty(len(self.jt_k))
        for e, (k, code) in enumerate(zip(self.jt_k, self.jt_code)):
            kind = self.cr_kind[k]
            if kind in (_POINT, _DIST, _ROLL):
                out[e] = -1.0
                continue
            # line row: c = (d x e)/|d| with d = Tb - Th (heel to ball), e = p - Th
            d = T[k, :2] - T2[k, :2]
            ev = P[self.cr_t[k], self.cr_j[k], :2] - T2[k, :2]
            nd = max(np.linalg.norm(d), 1e-6)
            cross = d[0] * ev[1] - d[1] * ev[0]
            if code // 10 == 1:          # the ball's place Tb
                dcross = np.array([ev[1], -ev[0]])
                dnorm = d / nd
            else:                        # the heel's place Th
                dcross = np.array([-ev[1] + d[1], ev[0] - d[0]])
                dnorm = -d / nd
            i = code % 10
            out[e] = dcross[i] / nd - cross * dnorm[i] / nd ** 2
        return out

    def hess(self, x, lam_f, lam_g):
        """Upper triangle of the Lagrangian's Hessian (``H_sp`` pattern)."""
        c = self.evaluate(x, True)
        t0 = time.perf_counter()
        if self.root_curvature == "none":
            vals = self._gauss_newton_entries(c, x, lam_f, lam_g)
        else:
            vals = self._whole_window_entries(c, x, lam_f, lam_g)
        data = np.bincount(self.h_pos, weights=vals, minlength=self.H_sp.nnz)
        data[self.hc_pos] += lam_f * self.hc_val
        self.n_eval["hessian"] += 1
        self.t_eval["hessian"] += time.perf_counter() - t0
        return data

    def _gauss_newton_entries(self, c, x, lam_f, lam_g):
        """The Gauss-Newton Hessian at the pattern's window entries (``h_flat`` order).

        The torque term per frame is one BLAS ``syrk`` (the upper triangle only) into a
        buffer kept across the calls (fresh, its 4 MB cost page faults at every
        iteration).  The image term and the points' curvature act on q alone: they are
        summed per frame in q (37 x 37) and spread to the window entries by the basis
        products, the spline's chain rule entry by entry (measured on a 20-frame
        segment: 0.5 against 3.2 ms for the window products; the torque term 0.9
        against 2.4 ms).
        """
        if self.w_torque:
            H = self._hess_buffer()
            Ju = self._torque_window(c)
            alpha = 2.0 * self.w_torque * lam_f
            for t in range(self.n):
                # C-ordered H[t]'s upper triangle is the lower one of its Fortran view
                _syrk(alpha, Ju[t].T, c=H[t].T, overwrite_c=1, lower=1)
            vals = H.reshape(-1).take(self.h_flat)
        else:
            vals = np.zeros(len(self.h_flat))
        Jq = c["J_proj"]
        wimg = lam_f * np.repeat(c["img_w"], 2, axis=1)
        A = np.matmul(Jq.transpose(0, 2, 1), wimg[:, :, None] * Jq)
        Hq = self._q_curvature(c, x, lam_f, lam_g)
        if Hq is not None:
            A += Hq
        vals[self.h_ctrl] += A.reshape(-1).take(self.hq_flat) * self.hq_coef
        return vals

    def _q_curvature(self, c, x, lam_f, lam_g):
        """Second derivatives of the points (37 x 37 per frame) weighted by the image
        residuals (positive part) and, optionally, the contact multipliers; or None."""
        Hq = None
        if self.image_curvature and lam_f:
            Hq = self._image_curvature(c, lam_f)
        if self.n_contact and self.contact_curvature:
            n = self.n
            lamP = self._contact_lambda(x, c, CONTACT_SCALE * lam_g[6 * n:6 * n + self.n_contact])
            if np.any(lamP):
                Hc = self._point_hessian(c, lamP)
                Hq = Hc if Hq is None else Hq + Hc
        return Hq

    def _whole_window_entries(self, c, x, lam_f, lam_g):
        """The diagnostic exact root-row / torque curvature: whole windows (slow)."""
        lay, n = self.lay, self.n
        Wc = lay.W_ctrl
        exact_torque = self.root_curvature in ("both", "torque")
        W = lay.win_x.shape[1]
        if self.w_torque and not exact_torque:
            Ju = self._torque_window(c)
            Ju *= np.sqrt(2.0 * self.w_torque * lam_f)
            H = np.matmul(Ju.transpose(0, 2, 1), Ju)
        else:
            H = np.zeros((n, W, W))
        Jp = self._q_to_window(c["J_proj"])
        wimg = lam_f * np.repeat(c["img_w"], 2, axis=1)
        H[:, :Wc, :Wc] += np.matmul(Jp.transpose(0, 2, 1), wimg[:, :, None] * Jp)
        Hq = self._q_curvature(c, x, lam_f, lam_g)
        if Hq is not None:
            T0 = self._q_window_map()
            H[:, :Wc, :Wc] += np.matmul(T0.transpose(0, 2, 1), np.matmul(Hq, T0))
        Hr = framemodel.physics_hessian_function(lay.fixed_points, self.root_curvature)
        lr = np.asarray(lam_g[:6 * n]).reshape(n, 6).T
        Hz = np.asarray(Hr.map(n)(c["Z"], *self.consts, self.cam, lr, lam_f * self.w_torque))
        H += self._zz_to_window(Hz.reshape(lay.nz, n, lay.nz).transpose(1, 0, 2))
        return H.reshape(-1).take(self.h_flat)

    def _torque_window(self, c):
        """The torques' Jacobian on the window (n, 31, W), each row x its weight's root."""
        Ju = self._z_to_window(c["J_u"])
        if self.u_w_sqrt is not None:
            Ju *= self.u_w_sqrt[None, :, None]
        return Ju

    def _hess_buffer(self):
        """The per-frame window Hessians (n, W, W) of the torque term, reused."""
        if self._H is None:
            W = self.lay.win_x.shape[1]
            self._H = np.empty((self.n, W, W))
        return self._H

    def _point_hessian(self, c, lamP):
        """``sum_j lamP_j . d^2 P_j / dq^2`` per frame (n, 37, 37); ``lamP`` (n, 54)."""
        if self._Hfk is None:
            self._Hfk = point_hessian_function().map(self.n)
        Hfk = np.asarray(self._Hfk(c["Z"][:N_D], self.prob.lengths, np.ascontiguousarray(lamP.T)))
        return Hfk.reshape(N_D, self.n, N_D).transpose(1, 0, 2)

    def _image_curvature(self, c, lam_f):
        """The positive part of the image term's curvature that Gauss-Newton leaves out.

        The image term's Hessian is ``J^T W J`` (Gauss-Newton) plus the residuals times
        the second derivatives of the projections.  Along a direction that moves a point
        along its camera ray the first is nearly zero, the second is not (the arc of a
        rotating limb is seen): without it the steps overshoot there and swing back.
        Measured on the OpenSim walk (60 fps, estimated key poses), a 42-frame segment
        took 122 iterations with the neck and the root roll swinging 0.3 rad from one
        iteration to the next (the image term's curvature along the step 286, its
        Gauss-Newton model 66); with this term 20, to the same optimum.  Only the part
        of each frame's matrix with positive eigenvalues is kept, so the Hessian stays
        positive semi-definite (where the residuals make the image term flatter than
        Gauss-Newton says, Gauss-Newton is merely cautious).  The perspective division's
        own curvature is left out (the points move a few centimetres at metres from the
        camera).
        """
        lamP = lam_f * self._image_point_gradient(c).reshape(self.n, -1)
        if not np.any(lamP):
            return None
        Hs = self._point_hessian(c, lamP)
        w, V = np.linalg.eigh(Hs)
        return np.matmul(V * np.maximum(w, 0.0)[:, None, :], V.transpose(0, 2, 1))

    def _image_point_gradient(self, c):
        """The image term's gradient with respect to the world points (n, 18, 3)."""
        seg, n = self.seg, self.n
        Xc = np.einsum("tab,tjb->tja", seg.cam_R, c["P"]) + seg.cam_t[:, None]
        iz = 1.0 / Xc[..., 2]
        f = seg.cam_f[:, None] * iz                                   # (n, 18)
        g = c["img_g"]                                                # d f / d proj (n, 18, 2)
        # d proj / d Xc = f / z [[1, 0, -x/z], [0, 1, -y/z]]: its transpose times g, in the
        # camera frame, then rotated to the world
        gc = np.empty((n, len(names.POINTS), 3))
        gc[..., 0] = f * g[..., 0]
        gc[..., 1] = f * g[..., 1]
        gc[..., 2] = -f * iz * (Xc[..., 0] * g[..., 0] + Xc[..., 1] * g[..., 1])
        return np.einsum("tja,tab->tjb", gc, seg.cam_R)

    def _contact_lambda(self, x, c, lam):
        """Contact multipliers as weights on the 54 point coordinates of each frame."""
        _, w1, w2 = self._contact_rows_at(x, c)
        out = np.zeros((self.n, 18, 3))
        np.add.at(out, (self.cr_t, self.cr_j), lam[:, None] * w1)
        dist = np.isin(self.cr_kind, _TWO_POINTS)
        if dist.any():
            np.add.at(out, (self.cr_t[dist], self.cr_i2[dist]), lam[dist, None] * w2[dist])
        return out.reshape(self.n, 54)
