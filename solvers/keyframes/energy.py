"""The energy of paper eq. (1) as weighted residuals with analytic Jacobians.

Every term is a residual divided by a standard deviation, so the energy is
``0.5 |r|^2`` in units of "one pixel of image error":

``E_p``  image projection of every annotated point (pixels);
``E_r``, ``E_s``  rigid, symmetric bones: exact here, since the poses are the
         skeleton model's (paired bones share one length; the pelvis is the
         hips' midpoint);
``E_c``  contacts: a ground point at its sole height above ``z = 0``; a
         contact point stationary between consecutive keyframes; two points
         at a constant distance;
``E_d``  bone directions: the hinted sign of the depth change ``dZ`` from a
         bone's parent to its child, or ``|dZ| <= parallel_m`` for
         "parallel", as one-sided (hinge) penalties stiff enough to act as
         constraints (1 mm of violation costs as much as a pixel); a hinted
         sign keeps ``|dZ|`` beyond ``hint_margin`` (the "parallel" width:
         the three codes partition ``dZ``);
priors   weak anthropometric priors on the bone proportions and the sole
         heights, the stated height, and for an unknown camera the focal
         length and the camera's tilt and roll; they only decide what the
         images leave free.

Residuals are grouped for the solver: per keyframe ``M`` rows with a fixed
layout (36 image rows, 17 hint rows, 4 ground rows, one row per distance
contact), which depend on that keyframe's points ``X[k]`` and on the shared
parameters; rows linking two keyframes (stationary contacts); and rows of the
shared parameters alone (priors).  :meth:`Energy.normal_blocks` composes
them with the pose parametrisation's Jacobian ``dX/dq`` and returns the
Gauss–Newton system directly, in blocks (:class:`~.lm.BlockArrow`: per
keyframe, neighbours coupled by the stationary contacts, shared parameters);
:meth:`Energy.normal_equations` returns the same system dense.
"""

from dataclasses import dataclass

import numpy as np

from .. import names
from ..skeleton.definition import DEFAULT_SOLE_HEIGHTS_M, default_bone_lengths
from .problem import (BONE_GROUP, HINT_CHILD_FARTHER, HINT_CHILD_NEARER, HINT_NONE, HINT_PARALLEL,
                      LENGTH_GROUPS, N_GROUPS)

__all__ = ["Weights", "SharedLayout", "Energy", "DEFAULT_GROUP_LENGTHS", "SOLE_DEFAULT", "sole_centre",
           "stationary_pair_sigma", "STATIONARY_CHAIN_POWER",
           "standing_height_groups", "HEIGHT_GROUPS"]

_P = names.POINT_INDEX
N_POINTS = len(names.POINTS)
N_BONES = len(names.BONES)
NX = 3 * N_POINTS

DEFAULT_GROUP_LENGTHS = np.array([default_bone_lengths()[list(BONE_GROUP).index(g)]
                                  for g in range(N_GROUPS)])
HEIGHT_GROUPS = [LENGTH_GROUPS.index(g) for g in ("femur", "tibia", "back", "neck", "head")]
SOLE_DEFAULT = np.array([DEFAULT_SOLE_HEIGHTS_M["ankle"], DEFAULT_SOLE_HEIGHTS_M["toe"]])
_FOOT = [_P[p] for p in names.FOOT_CONTACT_POINTS]
_FOOT_SOLE = np.array([0 if p.startswith("ankle") else 1 for p in names.FOOT_CONTACT_POINTS])
_ENDS = np.array([(_P[a], _P[b]) for a, b in names.BONE_ENDS.values()])
_LOG_DEFAULT_LENGTHS = np.log(DEFAULT_GROUP_LENGTHS)
_HEIGHT_GROUPS = np.array(HEIGHT_GROUPS)


def sole_centre(sole_heights, scale, lift=0.0):
    """Centre (2,) of the heel and ball sole priors (m): the actor's given heights
    (``KeyframeProblem.sole_heights``, NaN where not given), else the anthropometric
    default at ``scale`` plus the footwear's ``lift`` (``KeyframeProblem.sole_lift``),
    which does not scale with the body."""
    return np.where(np.isfinite(sole_heights), sole_heights, scale * SOLE_DEFAULT + lift)


# A stationary contact's rows tie consecutive keyframes, a chain: each of its n pairs gets
# Weights.stationary / n ** STATIONARY_CHAIN_POWER.  With the full width on every pair the
# chain let a planted foot walk away over many keyframes (a random walk: the place's spread
# grew as sqrt(n)); the square root keeps the whole chain's drift at the width, however
# many keyframes the contact spans.  Measured (session 30, docs/design/keyframes.md,
# "Session 30"): table 1's recordings with keyframes every 12 / 6 frames, the spread of a
# contact's places over its key poses up to 9.7 / 13.9 cm (2 / 14 phases over the
# interpolation's 8 cm, each a contact_moves refusal) -> 7.4 / 6.8 cm;
# benchmarks/keyframes.py --quick --seeds 10 (at most two pairs a contact) 3.60 / 3.78 ->
# 3.61 / 3.76 cm.
STATIONARY_CHAIN_POWER = 0.5


def stationary_pair_sigma(width, n_pairs):
    """Width (m) of each consecutive pair's stationary rows in a contact's chain of
    ``n_pairs`` pairs (``STATIONARY_CHAIN_POWER``)."""
    return float(width) / max(1, int(n_pairs)) ** STATIONARY_CHAIN_POWER


def standing_height_groups(group_lengths, heel):
    """Standing height (m) of the rest pose from the group lengths and the heel sole."""
    return float(np.sum(np.asarray(group_lengths)[HEIGHT_GROUPS]) + heel)


@dataclass
class Weights:
    """Standard deviations of the terms (pixels, metres, log units)."""

    pixel: float = 1.0               # image term (per annotated point, per axis)
    ground: float = 0.02             # sole height above the ground (m): feet roll in contact
    stationary: float = 0.03         # a contact point's drift over its keyframes (m; stationary_pair_sigma)
    distance: float = 5e-3           # distance contact (m)
    hint: float = 1e-3               # violation of a bone-direction hint (m)
    parallel_m: float = 0.02         # a "parallel" bone's ends differ in depth by less than this (m)
    # A bone hinted "parent_closer" or "child_closer" is not "parallel": its
    # ends differ in depth by more than this (m).  Without it the pose prior
    # and the noise lay a bone the images barely foreshorten (6 cm of depth
    # over a 30 cm humerus is 6 mm in the image) flat on the hinge at dZ = 0
    # (docs/design/keyframes.md, "Session 10: hinted bones kept off the hinge").
    hint_margin: float = 0.02
    length_prior: float = 0.15       # bone proportions vs anthropometry (log)
    length_prior_sign_free: float = 0.05  # the same in step 1, where the images say least
    height: float = 0.01             # stated standing height (m)
    sole: float = 0.015             # sole heights vs anthropometry (m)
    sole_given: float = 0.005       # sole heights vs the actor's given ones (m): a shoe's sole flexes
    focal_prior: float = 1.0         # log focal length vs its first guess
    roll_prior_deg: float = 10.0     # unknown static camera: roll about its axis
    tilt_prior_deg: float = 60.0     # unknown static camera: tilt
    tilt_prior_centre: float = 0.0   # rad: the priors' centres (level, or a measured world up)
    roll_prior_centre: float = 0.0


class SharedLayout:
    """Positions of the shared parameters.

    ``[log lengths (groups), camera (CameraModel order), soles (heel, ball),
    log scale, contact distances]``.
    """

    def __init__(self, n_cam, n_dist):
        self.lengths = slice(0, N_GROUPS)
        self.cam = slice(N_GROUPS, N_GROUPS + n_cam)
        self.soles = slice(self.cam.stop, self.cam.stop + 2)
        self.scale = self.soles.stop
        self.dist = slice(self.scale + 1, self.scale + 1 + n_dist)
        self.n = self.dist.stop
        self.n_cam = n_cam


class Energy:
    """Residuals of the keyframe energy and their Gauss–Newton system.

    Parameters
    ----------
    problem : KeyframeProblem
    camera : CameraModel
    weights : Weights
    scale_sigma, log_scale0 : float
        Prior on the log scale of the anthropometric lengths: tight when
        nothing fixes the metric scale.
    focal0 : float, optional
        Centre of the focal prior (pixels) when the focal length is unknown.
    """

    def __init__(self, problem, camera, weights, scale_sigma, log_scale0, focal0=None):
        self.p = problem
        self.cam = camera
        self.w = weights
        self.K = K = problem.K
        self.layout = SharedLayout(camera.n_params, len(problem.distance))
        self.scale_sigma = float(scale_sigma)
        self.log_scale0 = float(log_scale0)
        self.focal0 = focal0
        self.obs_w = np.sqrt(problem.weight) / weights.pixel                  # (K, 18), 0 unobserved
        # soles the user gave (footwear) are held near their values, not the
        # anthropometric default's; so are those the user said shoes lift: the
        # images do not measure a sole, and a wide prior lets it trade with the
        # depth and the scale (docs/design/keyframes.md, "Session 25")
        self._sole_given = np.isfinite(problem.sole_heights)
        held = self._sole_given | (np.asarray(problem.sole_lift) > 0)
        self._sole_sigma = np.where(held, weights.sole_given, weights.sole)
        self.uv = np.nan_to_num(problem.uv)
        self.hint = problem.hints.astype(int)                                  # (K, 17)
        sole = np.full((K, 4), -1)
        for c in problem.ground:
            sole[c.keys, _FOOT.index(c.point)] = c.sole
        self.ground_on = sole >= 0                                             # (K, 4)
        nd = len(problem.distance)
        self.dist_on = np.zeros((K, nd), bool)
        for i, c in enumerate(problem.distance):
            self.dist_on[c.keys, i] = True
        self.dist_pts = np.array([c.points for c in problem.distance], int).reshape(-1, 2)
        st = [(k1, k2, c.point) for c in problem.stationary for k1, k2 in zip(c.keys[:-1], c.keys[1:])]
        self.sta = np.array(st, int).reshape(-1, 3)
        self._sta_sig = np.array([stationary_pair_sigma(weights.stationary, len(c.keys) - 1)
                                  for c in problem.stationary for _ in c.keys[1:]], float)
        # The stationary rows couple keyframes k1 < k2; contact ranges cover
        # consecutive keyframes, so the Gauss-Newton matrix is block-
        # tridiagonal plus the shared rows (lm.BlockArrow).
        k1, k2 = self.sta[:, 0], self.sta[:, 1]
        self.block_tridiagonal = bool(np.all(k2 == k1 + 1))
        self._sta_k1 = np.eye(K)[:, k1] if len(k1) else np.zeros((K, 0))     # (K, P) one-hot
        self._sta_k2 = np.eye(K)[:, k2] if len(k2) else np.zeros((K, 0))
        self._sta_blocks = self._stationary_blocks() if len(k1) and self.block_tridiagonal and K > 1 else None
        self.rows_img = slice(0, 2 * N_POINTS)
        self.rows_hint = slice(self.rows_img.stop, self.rows_img.stop + N_BONES)
        self.rows_ground = slice(self.rows_hint.stop, self.rows_hint.stop + 4)
        self.rows_dist = slice(self.rows_ground.stop, self.rows_ground.stop + nd)
        self.M = self.rows_dist.stop
        # Fixed for the problem, used at every evaluation: the hint codes'
        # masks, the contacts' rows and weights, the projection rows' indices.
        code = self.hint
        self._far = code == HINT_CHILD_FARTHER
        self._near = code == HINT_CHILD_NEARER
        self._parallel = code == HINT_PARALLEL
        self._hinted = code != HINT_NONE
        self._jj = np.arange(N_POINTS)
        self._rows_hint = self.rows_hint.start + np.arange(N_BONES)
        self._rows_ground = self.rows_ground.start + np.arange(4)
        self._ground_w = self.ground_on.astype(float)
        self._ground_jx = self._ground_w / weights.ground
        self._ground_js = -self._ground_w / weights.ground
        self._sole_cols = self.layout.soles.start + _FOOT_SOLE
        self._dist_w = self.dist_on.astype(float)
        self._rows_dist = self.rows_dist.start + np.arange(nd)
        self._dist_cols = self.layout.dist.start + np.arange(nd)
        self._prior_jac = None

    def _stationary_blocks(self):
        """Constants that put the stationary rows into the blocks by products per keyframe.

        A stationary row depends on one point of two neighbouring keyframes, so its share
        of a keyframe's blocks is that keyframe's point Jacobian rows, weighted: ``D[k]``
        gains ``dX[k]^T diag(wd[k]) dX[k]``, ``E[k]`` gains ``-dX[k+1]^T diag(we[k]) dX[k]``,
        and the gradient and ``C`` gain ``dX[k]^T`` times the rows' residuals and shared
        Jacobians scattered to the keyframe by ``M``.  Only the stationary points' rows
        (``cols`` of the 54) take part.
        """
        K, sigs = self.K, self._sta_sig
        k1, k2, p = self.sta.T
        rows = 3 * p[:, None] + np.arange(3)                                   # (P, 3)
        cols = np.unique(rows)
        pos = np.searchsorted(cols, rows)                                      # (P, 3) into cols
        nr, P = len(cols), len(k1)
        wd = np.zeros((K, nr))
        we = np.zeros((K - 1, nr))
        M = np.zeros((K * nr, 3 * P))
        for i in range(P):
            sig = sigs[i]
            for c in range(3):
                wd[k1[i], pos[i, c]] += 1.0 / sig ** 2
                wd[k2[i], pos[i, c]] += 1.0 / sig ** 2
                we[k1[i], pos[i, c]] += 1.0 / sig ** 2
                M[k1[i] * nr + pos[i, c], 3 * i + c] -= 1.0 / sig
                M[k2[i] * nr + pos[i, c], 3 * i + c] += 1.0 / sig
        return cols, rows, wd, we, M

    # -- terms ---------------------------------------------------------------
    def frame_terms(self, X, shared, jac=True):
        """Per-keyframe residuals, with their point derivatives as one dense array.

        The solver takes the derivatives by kind of row (:meth:`_frame_terms`, in
        :meth:`normal_blocks`); this dense form is their definition, which the tests
        compare against.

        Returns
        -------
        r : ndarray (K, M)
        JX : ndarray (K, M, 54) or None
            Derivatives with respect to ``X[k].ravel()``.
        JS : ndarray (K, M, n_shared) or None
            Derivatives with respect to the shared parameters at fixed ``X``.
        """
        r, JS, parts = self._frame_terms(X, shared, jac)
        if not jac:
            return r, None, None
        K, M = self.K, self.M
        jp, g, gz, u = parts
        JX = np.zeros((K, M, N_POINTS, 3))
        jj = self._jj
        JX[:, 2 * jj, jj, :] = jp[:, :, 0, :]
        JX[:, 2 * jj + 1, jj, :] = jp[:, :, 1, :]
        pa, ch = _ENDS[:, 0], _ENDS[:, 1]
        rows = self._rows_hint
        JX[:, rows, ch, :] += g
        JX[:, rows, pa, :] -= g
        JX[:, self._rows_ground, _FOOT, 2] = gz
        if u is not None:
            a, b = self.dist_pts[:, 0], self.dist_pts[:, 1]
            JX[:, self._rows_dist, a, :] += u
            JX[:, self._rows_dist, b, :] -= u
        return r, JX.reshape(K, M, NX), JS

    def _frame_terms(self, X, shared, jac):
        """:meth:`frame_terms` with the point derivatives by kind of row, not as one
        mostly-zero (K, M, 54) array.

        Returns
        -------
        r : ndarray (K, M)
        JS : ndarray (K, M, n_shared) or None
        parts : tuple or None
            ``(jp, g, gz, u)``: the image rows' derivatives with respect to
            their point (K, 18, 2, 3); the hint rows' with respect to the
            child point, the parent's being the opposite (K, 17, 3); the
            ground rows' with respect to their foot point's height (K, 4); the
            distance rows' with respect to the first point, the second's
            being the opposite (K, n_distance, 3), or None without distance
            contacts.
        """
        K, M, w, L = self.K, self.M, self.w, self.layout
        R, t, f, dR, dt, df = self.cam.evaluate(shared[L.cam])
        soles = shared[L.soles]
        r = np.zeros((K, M))
        JS = np.zeros((K, M, L.n)) if jac else None
        jp = g = gz = u = None
        ncam = self.cam.n_params

        # E_p: projection
        Xc = np.einsum("kab,kjb->kja", R, X) + t[:, None, :]
        z = np.maximum(Xc[..., 2], 1e-6)
        xz, yz = Xc[..., 0] / z, Xc[..., 1] / z
        fk = f[:, None]
        ww = self.obs_w
        ru = ww * (fk * xz + self.cam.principal[0] - self.uv[..., 0])
        rv = ww * (fk * yz + self.cam.principal[1] - self.uv[..., 1])
        r[:, 0:2 * N_POINTS:2] = ru
        r[:, 1:2 * N_POINTS:2] = rv
        if jac:
            A = np.zeros((K, N_POINTS, 2, 3))
            A[..., 0, 0] = A[..., 1, 1] = fk / z
            A[..., 0, 2] = -fk * xz / z
            A[..., 1, 2] = -fk * yz / z
            A *= ww[..., None, None]
            jp = np.einsum("kjab,kbc->kjac", A, R)                          # (K, 18, 2, 3)
            if ncam:
                # batched products (BLAS) rather than einsum: this runs at every step
                dXc = X @ dR.transpose(0, 2, 1)[:, None] + dt[:, None, None, :]   # (p, K, 18, 3)
                Jc = A @ dXc.transpose(1, 2, 3, 0)                                # (K, 18, 2, p)
                Jc[..., 0, :] += (ww * xz)[..., None] * df
                Jc[..., 1, :] += (ww * yz)[..., None] * df
                JS[:, 0:2 * N_POINTS:2, L.cam] = Jc[:, :, 0, :]
                JS[:, 1:2 * N_POINTS:2, L.cam] = Jc[:, :, 1, :]

        # E_d: hints as hinges on dZ = depth(child) - depth(parent)
        pa, ch = _ENDS[:, 0], _ENDS[:, 1]
        d = X[:, ch] - X[:, pa]                                                # (K, 17, 3)
        dz = np.einsum("ka,kba->kb", R[:, 2], d)
        far, near = self._far, self._near
        mg = w.hint_margin
        viol = np.where(far, mg - dz, np.where(near, dz + mg,
                                                np.where(self._parallel, np.abs(dz) - w.parallel_m, -1.0)))
        active = (viol > 0) & self._hinted
        r[:, self.rows_hint] = np.where(active, viol, 0.0) / w.hint
        if jac:
            s = np.where(far, -1.0, np.where(near, 1.0, np.sign(dz)))
            s = np.where(active, s, 0.0) / w.hint                              # d r / d dz
            g = s[..., None] * R[:, 2][:, None, :]                              # (K, 17, 3)
            if self.cam.free_pose:
                ddz = np.einsum("pa,kba->kbp", dR[:, 2], d)
                JS[:, self.rows_hint, L.cam] = s[..., None] * ddz

        # E_c: ground contacts
        sl = soles[_FOOT_SOLE]
        r[:, self.rows_ground] = self._ground_w * (X[:, _FOOT, 2] - sl) / w.ground
        if jac:
            gz = self._ground_jx
            JS[:, self._rows_ground, self._sole_cols] = self._ground_js

        # E_c: constant distances
        if self.dist_pts.size:
            a, b = self.dist_pts[:, 0], self.dist_pts[:, 1]
            dd = X[:, a] - X[:, b]                                              # (K, n, 3)
            dn = np.maximum(np.linalg.norm(dd, axis=-1), 1e-12)
            on = self._dist_w
            r[:, self.rows_dist] = on * (dn - shared[L.dist]) / w.distance
            if jac:
                u = dd / dn[..., None] * (on / w.distance)[..., None]
                JS[:, self._rows_dist, self._dist_cols] = -on / w.distance
        return r, JS, ((jp, g, gz, u) if jac else None)

    def cross_terms(self, X):
        """Stationary contacts: residuals (P, 3) of ``X[k2, p] - X[k1, p]``."""
        if not len(self.sta):
            return np.zeros((0, 3))
        k1, k2, p = self.sta.T
        return (X[k2, p] - X[k1, p]) / self._sta_sig[:, None]

    def prior_terms(self, shared, jac=True):
        """Residuals (n,) and Jacobian (n, n_shared) of the priors on the shared parameters.

        Rows: the group lengths' proportions, the two soles, the log scale, then
        (when they apply) the stated height, the focal length, the camera's
        tilt and roll.  ``jac=False`` returns ``(r, None)``.
        """
        w, L = self.w, self.layout
        logs = shared[L.scale]
        scale = np.exp(logs)
        loglen = shared[L.lengths]
        soles = shared[L.soles]
        given = self._sole_given
        sd = sole_centre(self.p.sole_heights, scale, self.p.sole_lift)
        r = [(loglen - logs - _LOG_DEFAULT_LENGTHS) / w.length_prior,
             (soles - sd) / self._sole_sigma,
             [(logs - self.log_scale0) / self.scale_sigma]]
        if self.p.height_m is not None:
            glen = np.exp(loglen)
            r.append([(np.sum(glen[HEIGHT_GROUPS]) + soles[0] - self.p.height_m) / w.height])
        if self.cam.free_focal:
            i = L.cam.start + self.cam.focal_slot
            r.append([(shared[i] - np.log(self.focal0)) / w.focal_prior])
        if self.cam.free_pose:
            it, ir, _ = (L.cam.start + s for s in self.cam.pose_slots)
            st, sr = np.deg2rad(w.tilt_prior_deg), np.deg2rad(w.roll_prior_deg)
            r.append([(shared[it] - w.tilt_prior_centre) / st, (shared[ir] - w.roll_prior_centre) / sr])
        r = np.concatenate(r)
        if not jac:
            return r, None
        # the rows' constant entries are made once; the soles' and the
        # height's depend on the scale and the lengths
        if self._prior_jac is None:
            self._prior_jac = self._prior_jacobian_template(len(r))
        J = self._prior_jac.copy()
        row = N_GROUPS
        J[row:row + 2, L.scale] = np.where(given, 0.0, -scale * SOLE_DEFAULT / self._sole_sigma)
        if self.p.height_m is not None:
            J[row + 3, L.lengths.start + _HEIGHT_GROUPS] = glen[HEIGHT_GROUPS] / w.height
        return r, J

    def _prior_jacobian_template(self, n_rows):
        """:meth:`prior_terms`' Jacobian without its scale- and length-dependent entries."""
        w, L = self.w, self.layout
        J = np.zeros((n_rows, L.n))
        g = np.arange(N_GROUPS)
        J[g, L.lengths.start + g] = 1.0 / w.length_prior
        J[g, L.scale] = -1.0 / w.length_prior
        row = N_GROUPS
        for i in range(2):
            J[row + i, L.soles.start + i] = 1.0 / self._sole_sigma[i]
        row += 2
        J[row, L.scale] = 1.0 / self.scale_sigma
        row += 1
        if self.p.height_m is not None:
            J[row, L.soles.start] += 1.0 / w.height
            row += 1
        if self.cam.free_focal:
            J[row, L.cam.start + self.cam.focal_slot] = 1.0 / w.focal_prior
            row += 1
        if self.cam.free_pose:
            it, ir, _ = (L.cam.start + s for s in self.cam.pose_slots)
            J[row, it] = 1.0 / np.deg2rad(w.tilt_prior_deg)
            J[row + 1, ir] = 1.0 / np.deg2rad(w.roll_prior_deg)
        J.flags.writeable = False
        return J

    # -- Gauss–Newton system -------------------------------------------------
    def cost(self, X, shared):
        """``0.5 |r|^2`` of all terms."""
        r, _, _ = self.frame_terms(X, shared, jac=False)
        rc = self.cross_terms(X)
        rp, _ = self.prior_terms(shared, jac=False)
        return 0.5 * (float(np.sum(r * r)) + float(np.sum(rc * rc)) + float(rp @ rp))

    def normal_equations(self, X, dXdq, dXds, shared):
        """Cost, gradient and Gauss–Newton matrix over ``[q (K x nq), shared]``.

        Parameters
        ----------
        X : ndarray (K, 18, 3)
        dXdq : ndarray (K, 54, nq)
            Jacobian of each keyframe's points with respect to its own
            coordinates.
        dXds : ndarray (K, 54, n_shared) or None
            Jacobian of the points with respect to the shared parameters
            (through the bone lengths).
        shared : ndarray

        Returns
        -------
        cost : float
        g : ndarray (K * nq + n_shared,)
        A : ndarray (same, same)
        """
        cost, g, A = self.normal_blocks(X, dXdq, dXds, shared)
        return cost, g, A if isinstance(A, np.ndarray) else A.dense()

    def normal_blocks(self, X, dXdq, dXds, shared):
        """:meth:`normal_equations` with the matrix as an :class:`~.lm.BlockArrow`.

        A dense matrix is returned instead when a stationary contact couples
        keyframes that are not neighbours (not block-tridiagonal).
        """
        from .lm import BlockArrow
        K, ns = self.K, self.layout.n
        nq = dXdq.shape[-1]
        r, JS, (jp, g, gz, u) = self._frame_terms(X, shared, jac=True)
        # Each row depends on one or two points: the rows' Jacobian is gathered
        # from dX/d[q, shared] by kind of row (batched 2 x 3 and 1 x 3 products)
        # rather than multiplied out of a (K, M, 54) array that is 95 % zeros.
        dX = dXdq if dXds is None else np.concatenate([dXdq, dXds], axis=-1)
        n = dX.shape[-1]
        dX4 = dX.reshape(K, N_POINTS, 3, n)
        J = np.empty((K, self.M, n))
        J[:, self.rows_img] = (jp @ dX4).reshape(K, 2 * N_POINTS, n)
        pa, ch = _ENDS[:, 0], _ENDS[:, 1]
        J[:, self.rows_hint] = (g[:, :, None, :] @ (dX4[:, ch] - dX4[:, pa]))[:, :, 0]
        J[:, self.rows_ground] = gz[..., None] * dX4[:, _FOOT, 2]
        if u is not None:
            a, b = self.dist_pts[:, 0], self.dist_pts[:, 1]
            J[:, self.rows_dist] = (u[:, :, None, :] @ (dX4[:, a] - dX4[:, b]))[:, :, 0]
        Jq = J[..., :nq]
        Js = JS if dXds is None else JS + J[..., nq:]
        JqT = Jq.transpose(0, 2, 1)
        D = JqT @ Jq
        C = JqT @ Js
        Js2 = Js.reshape(-1, ns)
        S = Js2.T @ Js2
        gq = (JqT @ r[:, :, None])[..., 0]
        gs = Js2.T @ r.ravel()
        cost = 0.5 * float(np.sum(r * r))
        E = None
        cross = None
        if self._sta_blocks is not None:
            rc = self.cross_terms(X)                                              # (P, 3)
            cost += 0.5 * float(np.sum(rc * rc))
            cols, rows, wd, we, M = self._sta_blocks
            k1, k2, _ = self.sta.T
            dS = dXdq[:, cols]                                                    # (K, nr, nq)
            dST = dS.transpose(0, 2, 1)
            D += (dST * wd[:, None, :]) @ dS
            E = -(dST[1:] * we[:, None, :]) @ dS[:-1]
            nr = len(cols)
            gq += (dST @ (M @ rc.ravel()).reshape(K, nr, 1))[..., 0]
            if dXds is not None:
                sig = self._sta_sig[:, None, None]
                Jsh = (dXds[k2[:, None], rows] - dXds[k1[:, None], rows]) / sig   # (P, 3, ns)
                Jsh2 = Jsh.reshape(-1, ns)
                C += dST @ (M @ Jsh2).reshape(K, nr, ns)
                S += Jsh2.T @ Jsh2
                gs += Jsh2.T @ rc.ravel()
        elif len(self.sta):
            rc = self.cross_terms(X)                                              # (P, 3)
            cost += 0.5 * float(np.sum(rc * rc))
            sig = self._sta_sig[:, None, None]
            k1, k2, p = self.sta.T
            rows = 3 * p[:, None] + np.arange(3)                                   # (P, 3)
            J1 = -dXdq[k1[:, None], rows] / sig                                   # (P, 3, nq)
            J2 = dXdq[k2[:, None], rows] / sig
            J1T, J2T = J1.transpose(0, 2, 1), J2.transpose(0, 2, 1)
            H1, H2 = self._sta_k1, self._sta_k2
            P = len(k1)
            D += (H1 @ (J1T @ J1).reshape(P, -1) + H2 @ (J2T @ J2).reshape(P, -1)).reshape(K, nq, nq)
            gq += H1 @ (J1T @ rc[:, :, None])[..., 0] + H2 @ (J2T @ rc[:, :, None])[..., 0]
            cross = J2T @ J1                                                       # A[k2, k1] blocks
            if dXds is not None:
                Jsh = (dXds[k2[:, None], rows] - dXds[k1[:, None], rows]) / sig   # (P, 3, ns)
                C += (H1 @ (J1T @ Jsh).reshape(P, -1) + H2 @ (J2T @ Jsh).reshape(P, -1)).reshape(K, nq, ns)
                Jsh2 = Jsh.reshape(-1, ns)
                S += Jsh2.T @ Jsh2
                gs += Jsh2.T @ rc.ravel()
            if self.block_tridiagonal and K > 1:
                E = (H1[:-1] @ cross.reshape(P, -1)).reshape(K - 1, nq, nq)
                cross = None
        rp, Jp = self.prior_terms(shared)
        cost += 0.5 * float(rp @ rp)
        S += Jp.T @ Jp
        gs += Jp.T @ rp
        g = np.concatenate([gq.ravel(), gs])
        A = BlockArrow(D, E, C, S)
        if cross is not None:
            A = A.dense()
            for (k1_, k2_, _), c in zip(self.sta, cross):
                A[k2_ * nq:(k2_ + 1) * nq, k1_ * nq:(k1_ + 1) * nq] += c
                A[k1_ * nq:(k1_ + 1) * nq, k2_ * nq:(k2_ + 1) * nq] += c.T
        return cost, g, A

    # -- reporting ---------------------------------------------------------
    def reprojection_px(self, X, shared):
        """Image error (pixels) of every annotated point: (K, 18), NaN where unannotated."""
        R, t, f, *_ = self.cam.evaluate(shared[self.layout.cam])
        Xc = np.einsum("kab,kjb->kja", R, X) + t[:, None, :]
        uv = f[:, None, None] * Xc[..., :2] / Xc[..., 2:] + self.cam.principal
        return np.linalg.norm(uv - self.p.uv, axis=-1)
