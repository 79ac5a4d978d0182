"""The tracking objective of one segment and its analytic sparse Jacobian.

Between keyframes ``0`` and ``T`` the unknowns are the free point positions at
the in-between frames ``1 .. T-1`` and one template weight ``beta`` per region
and frame.  With ``p_rt(x)`` the kernel histogram of region ``r`` at frame
``t`` and ``H_r(beta) = (1 - beta) h_r0 + beta h_r1`` the interpolated keyframe
template, the energy is (paper §5.1, appendix A)

    E = sum_rt rho(d(p_rt, H_r(beta_rt)))
        + lambda_e    sum_t |x_{t-1} - 2 x_t + x_{t+1}|^2
        + lambda_beta sum_t (beta_{r,t} - beta_{r,t-1})^2
        + lambda_L    sum_t (|b_t - a_t| - l_t)^2          (optional: bone lengths)
        + sum_t w_t   |x_{t+1} - x_t - m_t|^2             (optional: local flow m_t)

with ``d`` the Bhattacharyya distance, written as the Hellinger residual
``(sqrt(p) - sqrt(H)) / sqrt(2)`` whose squared norm is ``1 - sum sqrt(p H)``,
and ``rho(d) = log(1 + d^2 / (2 sigma^2))`` the Lorentzian.  ``beta`` is 0 at
the first keyframe and 1 at the second.  The smoothness term penalises the
second difference (pixels): linear motion costs nothing, so the term never
pulls a moving limb back towards a standstill.  The two optional terms are
this project's additions (``docs/design/tracking.md``): ``l_t`` interpolates
the keyframes' bone lengths, ``m_t`` are Lucas-Kanade displacements.

The Lorentzian is folded into the residuals: with ``f`` the scaled Hellinger
vector of a region and ``z = |f|^2``, the solver sees ``alpha f`` and the
Jacobian ``(rho'(z) / alpha) df/dx`` with ``alpha = sqrt(rho(z) / z)``, so the
cost ``rho(z)`` and its gradient are exact and the Gauss-Newton model stays
positive semi-definite (the construction scipy uses for its own losses).

Each region's ``M`` residuals depend on at most five unknowns (two endpoints
and its ``beta``), so they are handed to the solver compressed: with
``J_g = Q_g R_g`` (thin QR), the residuals ``Q_g^T r_g`` (five) and
``sqrt(|r_g|^2 - |Q_g^T r_g|^2)`` (one, constant to first order) give the same
cost and exactly the same Gauss-Newton model, ``|r + J s|^2``, as the ``M``
originals.  The Jacobian shrinks from ``M`` to six rows per region, and so
does the work of forming ``J^T J`` (:mod:`.solve`).
"""

import numpy as np
import scipy.sparse as sp

from .features import region_histograms

__all__ = ["SegmentProblem"]

EPS = 1e-3   # keeps d sqrt(p) / dp finite at empty bins


class SegmentProblem:
    """Residuals and Jacobian of one segment for ``scipy.optimize.least_squares``.

    Parameters
    ----------
    Q : ndarray (T+1, H, W) uint8
        Bin images of the segment's frames, keyframes included.
    n_bins : int
    ends : ndarray (G, 2) int
        Point indices of each bone region.
    discs : ndarray (D,) int
        Point indices of each disc region.
    state : ndarray (T+1, P, 2)
        Point positions: keyframe rows and fixed entries are kept, free
        entries are overwritten by the unknowns.
    free : ndarray (T+1, P) bool
        Which point positions are unknown (never at the keyframes).
    templates : ndarray (2, R, M)
        Region histograms at the two keyframes (bones first, then discs).
    half_height : ndarray (T+1, G)
        Ellipse semi-axis across each bone at each frame (px).
    radius : ndarray (T+1, D)
        Disc radius at each frame (px).
    stride : ndarray (R,) int
        Pixel sampling step of each region.
    alpha : float
        Ellipse semi-axis along the bone as a fraction of its length.
    sigma, lambda_e, lambda_beta : float
        Lorentzian scale and smoothness weights.
    motion, motion_weight : ndarray (T, P, 2) and (T, P), optional
        Measured displacements of every point from frame ``t`` to ``t + 1``
        (local flow) and the weight (per px^2) of the term
        ``motion_weight |x_{t+1} - x_t - motion|^2``.
    bone_length, lambda_length : ndarray (T+1, G) and float, optional
        Expected image length of every bone (px) and the weight (per px^2) of
        ``lambda_length (|b - a| - bone_length)^2`` (0: off).
    region_weight : ndarray (T+1, R), optional
        Weight of each region's image term at each frame (default 1; the
        occlusion pass lowers it where a region is hidden).
    """

    def __init__(self, Q, n_bins, ends, discs, state, free, templates, half_height,
                 radius, stride, alpha, sigma, lambda_e, lambda_beta, region_weight=None,
                 motion=None, motion_weight=None, bone_length=None, lambda_length=0.0):
        self.Q = Q
        self.M = int(n_bins)
        self.ends = np.asarray(ends, np.int64).reshape(-1, 2)
        self.discs = np.asarray(discs, np.int64).reshape(-1)
        self.state0 = np.array(state, float)
        self.free = np.asarray(free, bool)
        T1, P = self.free.shape
        self.T = T1 - 1
        self.P = P
        self.G = len(self.ends)
        self.D = len(self.discs)
        self.R = self.G + self.D
        if self.T < 2:
            raise ValueError("a segment needs at least one frame between its keyframes")
        if self.free[0].any() or self.free[-1].any():
            raise ValueError("keyframe positions cannot be free")
        self.n_in = self.T - 1
        self.h0 = np.asarray(templates[0], float)
        self.h1 = np.asarray(templates[1], float)
        self.half_height = np.asarray(half_height, float).reshape(T1, self.G)
        self.radius = np.asarray(radius, float).reshape(T1, self.D)
        self.stride = np.asarray(stride, np.int64).reshape(self.R)
        self.alpha = float(alpha)
        self.sigma = float(sigma)
        self.lambda_e = float(lambda_e)
        self.lambda_beta = float(lambda_beta)
        w = np.ones((T1, self.R)) if region_weight is None else np.asarray(region_weight, float)
        self.region_weight = np.broadcast_to(w, (T1, self.R))
        self.lambda_length = float(lambda_length) if bone_length is not None else 0.0
        self.bone_length = (np.zeros((T1, self.G)) if bone_length is None
                            else np.asarray(bone_length, float).reshape(T1, self.G))
        if motion is None or motion_weight is None:
            self.motion = np.zeros((self.T, P, 2))
            self.motion_weight = np.zeros((self.T, P))
        else:
            self.motion = np.asarray(motion, float).reshape(self.T, P, 2)
            self.motion_weight = np.asarray(motion_weight, float).reshape(self.T, P)

        # unknowns: free coordinates (t, p, k order), then beta (t, r order)
        self.var = -np.ones((T1, P, 2), np.int64)
        nf = int(self.free.sum())
        self.var[self.free] = np.arange(2 * nf).reshape(nf, 2)
        self.n_x = 2 * nf
        self.n_beta = self.n_in * self.R
        self.n = self.n_x + self.n_beta
        self._build_pattern()
        self._cache_key = None

    # ------------------------------------------------------------------ layout
    def initial_guess(self, guess=None):
        """Unknowns from a guess of the positions, linear in beta.

        Parameters
        ----------
        guess : ndarray (T+1, P, 2), optional
            Guessed positions; the default interpolates the known positions
            (keyframes and fixed entries) linearly.  A guess is bent so that
            it meets every fixed entry: its miss there is spread linearly
            between the neighbouring known positions.
        """
        X = self.state0.copy()
        T = self.T
        t = np.arange(T + 1, dtype=float)
        for p in range(self.P):
            known = np.flatnonzero(~self.free[:, p])
            for k in range(2):
                X[:, p, k] = np.interp(t, known, self.state0[known, p, k])
                if guess is not None:
                    miss = self.state0[known, p, k] - guess[known, p, k]
                    X[:, p, k] = guess[:, p, k] + np.interp(t, known, miss)
        beta = np.repeat((np.arange(1, T) / T)[:, None], self.R, axis=1)
        return np.concatenate([X[self.free].reshape(-1), beta.reshape(-1)])

    def bounds(self):
        """``(lower, upper)``: beta in [0, 1], positions unbounded."""
        lo = np.full(self.n, -np.inf)
        hi = np.full(self.n, np.inf)
        lo[self.n_x:] = 0.0
        hi[self.n_x:] = 1.0
        return lo, hi

    def unpack(self, z):
        """Return ``(state (T+1, P, 2), beta (T+1, R))`` for the unknowns ``z``."""
        X = self.state0.copy()
        X[self.free] = z[: self.n_x].reshape(-1, 2)
        beta = np.empty((self.T + 1, self.R))
        beta[0] = 0.0
        beta[-1] = 1.0
        beta[1:-1] = z[self.n_x:].reshape(self.n_in, self.R)
        return X, beta

    def _build_pattern(self):
        """Sparsity pattern: histogram rows first, then the two smoothness blocks."""
        n_in, R, M, G = self.n_in, self.R, self.M, self.G
        tt = np.arange(1, self.T)
        # columns of each region's state coordinates: (n_in, R, 4), -1 if fixed
        cols = -np.ones((n_in, R, 4), np.int64)
        if G:
            cols[:, :G, 0:2] = self.var[tt][:, self.ends[:, 0]]
            cols[:, :G, 2:4] = self.var[tt][:, self.ends[:, 1]]
        if self.D:
            cols[:, G:, 0:2] = self.var[tt][:, self.discs]
        beta_col = self.n_x + np.arange(n_in * R).reshape(n_in, R)
        allcols = np.concatenate([cols, beta_col[..., None]], axis=2)   # (n_in, R, 5)
        self._hist_cols = allcols
        valid = allcols >= 0                                              # (n_in, R, 5)
        self._hist_valid = valid
        # compressed rows of group (t, r): 5 rows with the valid columns of
        # the upper-triangular factor, then the remainder row (no entries)
        rows_valid = np.broadcast_to(valid[:, :, None, :], (n_in, R, 5, 5))
        self._hist_mask = np.concatenate(
            [rows_valid, np.zeros((n_in, R, 1, 5), bool)], axis=2)        # (n_in, R, 6, 5)
        cols6 = np.broadcast_to(allcols[:, :, None, :], self._hist_mask.shape)
        self._hist_indices = cols6[self._hist_mask]
        row_nnz = self._hist_mask.sum(axis=3).reshape(-1)
        self.n_hist_rows = n_in * R * 6
        # bone lengths: rows (t, g) at the in-between frames, columns a, b
        if self.lambda_length > 0 and G:
            self._len_valid = cols[:, :G, :] >= 0                          # (n_in, G, 4)
            self._len_indices = cols[:, :G, :][self._len_valid]
            len_nnz = self._len_valid.sum(axis=2).reshape(-1)
            self.n_length_rows = n_in * G
        else:
            self._len_valid = np.zeros((n_in, 0, 4), bool)
            self._len_indices = np.zeros(0, np.int64)
            len_nnz = np.zeros(0, np.int64)
            self.n_length_rows = 0
        row_nnz = np.concatenate([row_nnz, len_nnz])

        # state smoothness: rows (t=1..T-1, p, k), residual s*(X[t-1] - 2X[t] + X[t+1])
        s_e = np.sqrt(2.0 * self.lambda_e)
        t_, p_ = np.meshgrid(np.arange(1, self.T), np.arange(self.P), indexing="ij")
        near = self.free[t_ - 1, p_] | self.free[t_, p_] | self.free[t_ + 1, p_]
        t_, p_ = t_[near], p_[near]
        st = np.stack([np.repeat(t_, 2), np.repeat(p_, 2), np.tile([0, 1], len(t_))], axis=1)
        n_rows = len(st)
        rows, cols_s, vals = [], [], []
        for dt, c in ((-1, 1.0), (0, -2.0), (1, 1.0)):
            v = self.var[st[:, 0] + dt, st[:, 1], st[:, 2]]
            ok = v >= 0
            rows.append(np.flatnonzero(ok))
            cols_s.append(v[ok])
            vals.append(np.full(int(ok.sum()), s_e * c))
        self.n_smooth_rows = n_rows
        smooth = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols_s))),
                               shape=(n_rows, self.n))
        self._smooth_rows = st
        # beta smoothness: rows (t=0..T-1, r): s*(beta[t+1] - beta[t])
        s_b = np.sqrt(2.0 * self.lambda_beta)
        tb, rb = np.meshgrid(np.arange(self.T), np.arange(R), indexing="ij")
        tb, rb = tb.reshape(-1), rb.reshape(-1)
        row_b = tb * R + rb
        lo_ = tb >= 1
        hi_ = tb + 1 <= self.T - 1
        bsm = sp.csr_matrix(
            (np.concatenate([np.full(int(lo_.sum()), -s_b), np.full(int(hi_.sum()), s_b)]),
             (np.concatenate([row_b[lo_], row_b[hi_]]),
              np.concatenate([self.n_x + (tb[lo_] - 1) * R + rb[lo_], self.n_x + tb[hi_] * R + rb[hi_]]))),
            shape=(self.T * R, self.n))
        self.n_beta_rows = self.T * R
        # motion: rows (t, p, k) with a weight and a free end
        mw = self.motion_weight
        moving = (mw > 0) & (self.free[:-1] | self.free[1:])
        tp = np.argwhere(moving)
        self._mot_t, self._mot_p = tp[:, 0], tp[:, 1]
        s_m = np.repeat(np.sqrt(2.0 * mw[tp[:, 0], tp[:, 1]]), 2)
        self._mot_s = s_m
        mt = np.repeat(tp[:, 0], 2)
        mp = np.repeat(tp[:, 1], 2)
        mk = np.tile([0, 1], len(tp))
        rows, cols_m, vals = [], [], []
        for dt, c in ((0, -1.0), (1, 1.0)):
            v = self.var[mt + dt, mp, mk]
            ok = v >= 0
            rows.append(np.flatnonzero(ok))
            cols_m.append(v[ok])
            vals.append(c * s_m[ok])
        self.n_motion_rows = 2 * len(tp)
        mot = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols_m))),
                            shape=(self.n_motion_rows, self.n))
        const = sp.vstack([smooth, bsm, mot]).tocsr()
        self._const_data = const.data
        self._const_indices = const.indices
        head = np.concatenate([[0], np.cumsum(row_nnz)])
        self._indptr = np.concatenate([head, head[-1] + const.indptr[1:]]).astype(np.int64)
        self._indices = np.concatenate([self._hist_indices, self._len_indices,
                                        self._const_indices]).astype(np.int64)
        self.m = (self.n_hist_rows + self.n_length_rows + self.n_smooth_rows + self.n_beta_rows
                  + self.n_motion_rows)
        st = np.asarray(self._smooth_rows, np.int64).reshape(-1, 3)
        self._smooth_t, self._smooth_p, self._smooth_k = st[:, 0], st[:, 1], st[:, 2]

    # --------------------------------------------------------------- features
    def histograms(self, X, jacobian=True):
        """Histograms of every region at the in-between frames.

        Returns ``p (n_in, R, M)`` and ``dp (n_in, R, M, 4)`` (zeros where a
        region has fewer coordinates).
        """
        n_in, G, D, M = self.n_in, self.G, self.D, self.M
        tt = np.arange(1, self.T)
        p = np.empty((n_in, self.R, M))
        dp = np.zeros((n_in, self.R, M, 4)) if jacobian else None
        a = X[tt][:, self.ends[:, 0]].reshape(-1, 2)
        b = X[tt][:, self.ends[:, 1]].reshape(-1, 2)
        c = X[tt][:, self.discs].reshape(-1, 2)
        pg, dpg, pd, dpd = region_histograms(
            self.Q, np.repeat(tt, G), a, b, self.half_height[tt].reshape(-1), self.alpha,
            np.tile(self.stride[:G], n_in), np.repeat(tt, D), c, self.radius[tt].reshape(-1),
            np.tile(self.stride[G:], n_in), M, jacobian)
        p[:, :G] = pg.reshape(n_in, G, M)
        p[:, G:] = pd.reshape(n_in, D, M)
        if jacobian:
            dp[:, :G] = dpg.reshape(n_in, G, M, 4)
            dp[:, G:, :, :2] = dpd.reshape(n_in, D, M, 2)
        return p, dp

    def distances(self, z):
        """Bhattacharyya distance of every region at every frame ``(T+1, R)`` (0 at keys)."""
        X, beta = self.unpack(z)
        if self._cache_key == z.tobytes():      # the solver's last evaluation: no new histograms
            p = self._cache["p"]
        else:
            p, _ = self.histograms(X, jacobian=False)
        b = beta[1:-1, :, None]
        H = (1.0 - b) * self.h0 + b * self.h1
        bc = np.sum(np.sqrt(p * H), axis=2)
        d = np.zeros((self.T + 1, self.R))
        d[1:-1] = np.sqrt(np.clip(1.0 - bc, 0.0, 1.0))
        return d

    def _evaluate(self, z):
        # the compressed residuals need the Jacobian: both are always computed
        key = z.tobytes()
        if self._cache_key == key:
            return self._cache
        X, beta = self.unpack(z)
        p, dp = self.histograms(X, True)
        b = beta[1:-1, :, None]
        H = (1.0 - b) * self.h0 + b * self.h1
        sp_ = np.sqrt(p + EPS)
        sq = np.sqrt(H + EPS)
        scale = 1.0 / (2.0 * self.sigma)   # |f|^2 = d^2 / (2 sigma^2)
        f = (sp_ - sq) * scale
        zz = np.sum(f * f, axis=2)
        small = zz < 1e-10
        zs = np.where(small, 1.0, zz)
        rho = np.log1p(zz)
        a = np.where(small, 1.0 - 0.25 * zz, np.sqrt(np.where(small, 1.0, rho / zs)))
        w = np.sqrt(2.0 * self.region_weight[1:-1])
        res_full = (w * a)[..., None] * f                            # (n_in, R, M)
        g = (w * (1.0 / (1.0 + zz)) / a)[..., None]                  # (n_in, R, 1)
        dfdp = scale / (2.0 * sp_)                                   # (n_in, R, M)
        Jx = (g * dfdp)[..., None] * dp                              # (n_in, R, M, 4)
        Jb = g * (-scale * (self.h1 - self.h0) / (2.0 * sq))        # (n_in, R, M)
        Jall = np.concatenate([Jx, Jb[..., None]], axis=3)           # (n_in, R, M, 5)
        Jall[~np.broadcast_to(self._hist_valid[:, :, None, :], Jall.shape)] = 0.0
        Qf, Rf = np.linalg.qr(Jall)                                  # (.., M, 5), (.., 5, 5)
        proj = (Qf.transpose(0, 1, 3, 2) @ res_full[..., None])[..., 0]
        rest = np.sqrt(np.maximum(np.sum(res_full ** 2, axis=2) - np.sum(proj ** 2, axis=2), 0.0))
        res_h = np.concatenate([proj, rest[..., None]], axis=2)     # (n_in, R, 6)
        s_e = np.sqrt(2.0 * self.lambda_e)
        acc = X[:-2] - 2.0 * X[1:-1] + X[2:]
        res_s = s_e * acc[self._smooth_t - 1, self._smooth_p, self._smooth_k]
        res_b = np.sqrt(2.0 * self.lambda_beta) * np.diff(beta, axis=0).reshape(-1)
        step = X[self._mot_t + 1, self._mot_p] - X[self._mot_t, self._mot_p]
        res_m = self._mot_s * (step - self.motion[self._mot_t, self._mot_p]).reshape(-1)
        res_l = np.zeros(0)
        data_l = np.zeros(0)
        if self.n_length_rows:
            tt = np.arange(1, self.T)
            e = X[tt][:, self.ends[:, 1]] - X[tt][:, self.ends[:, 0]]      # (n_in, G, 2)
            L = np.maximum(np.linalg.norm(e, axis=2), 1e-6)
            s_l = np.sqrt(2.0 * self.lambda_length)
            res_l = (s_l * (L - self.bone_length[1:-1])).reshape(-1)
            u = e / L[..., None]
            dl = s_l * np.concatenate([-u, u], axis=2)                    # (n_in, G, 4)
            data_l = dl[self._len_valid]
        res = np.concatenate([res_h.reshape(-1), res_l, res_s, res_b, res_m])
        R6 = np.concatenate([Rf, np.zeros(Rf.shape[:2] + (1, 5))], axis=2)
        data_h = R6[self._hist_mask]
        out = {"res": res, "X": X, "beta": beta, "p": p,
               "data": np.concatenate([data_h, data_l, self._const_data])}
        self._cache_key = key
        self._cache = out
        return out

    def fun(self, z):
        """Residual vector (m,)."""
        return self._evaluate(z)["res"]

    def jac(self, z):
        """Sparse Jacobian (m, n), CSR."""
        out = self._evaluate(z)
        return sp.csr_matrix((out["data"], self._indices, self._indptr), shape=(self.m, self.n))
