"""Starting guess for a segment: kernel tracking frame by frame from both keyframes.

The batch objective (:mod:`.objective`) converges to the right answer only
from a start within about one region size of it.  Linear interpolation of the
keyframes is such a start for a slow limb but not for a swinging leg, which
leaves the straight line by many times its width within a few frames.  Frame
to frame, however, every region moves little, so each point is first
followed sequentially, forward from the first keyframe and backward from the
second, with the same regions and templates as the batch problem (template
weight fixed at ``t / T``) and a constant-velocity prior; each frame is a
small robust Gauss-Newton (Levenberg-Marquardt) problem in the positions of
that frame only.  The two passes are blended per frame and point, each
trusted most near its own keyframe and where its histograms match better.
"""

import numpy as np

from . import flow
from .features import region_histograms
from .objective import EPS

__all__ = ["sequential_guess"]


class _FrameProblem:
    """Robust histogram cost of all regions at one frame, as a function of the positions."""

    def __init__(self, Q, model, half_height, radius, stride, alpha, sigma, M):
        self.Q = Q
        self.model = model
        self.G = len(model.bones)
        self.D = len(model.discs)
        self.hh = half_height
        self.rad = radius
        self.stride = stride
        self.alpha = alpha
        self.scale = 1.0 / (2.0 * sigma)
        self.M = M
        P = model.n_points
        # coordinate columns of every region (bones: a, b; discs: c)
        cols = []
        for g in range(self.G):
            a, b = model.bone_ends[g]
            cols.append([2 * a, 2 * a + 1, 2 * b, 2 * b + 1])
        for p in model.discs:
            cols.append([2 * p, 2 * p + 1])
        self.cols = cols
        self.n = 2 * P
        # flat scatter indices of every region's gradient and matrix entries
        # (bones fill 4 coordinates, discs 2 of their 4 slots)
        gi, hi, gsel, hsel = [], [], [], []
        for r, c in enumerate(cols):
            k = len(c)
            for a in range(k):
                gi.append(c[a])
                gsel.append(r * 4 + a)
                for b in range(k):
                    hi.append(c[a] * self.n + c[b])
                    hsel.append((r * 4 + a) * 4 + b)
        self._gi, self._hi = np.array(gi), np.array(hi)
        self._gsel, self._hsel = np.array(gsel), np.array(hsel)

    def evaluate(self, fi, X, H, weight, jacobian=True):
        """Cost, gradient and Gauss-Newton matrix at frame ``fi`` of ``Q`` for positions ``X``.

        ``fi`` and ``X`` may hold several frames at once (independent
        problems stacked): ``fi (K,)``, ``X (K, P, 2)``, ``H (K, R, M)``,
        ``weight (K, R)``.  Returns per-problem costs ``(K,)``, gradients
        ``(K, 2P)`` and matrices ``(K, 2P, 2P)``.
        """
        K = len(fi)
        G, D, M = self.G, self.D, self.M
        R = G + D
        p = np.empty((K, R, M))
        a = X[:, self.model.bone_ends[:, 0]].reshape(-1, 2)
        b = X[:, self.model.bone_ends[:, 1]].reshape(-1, 2)
        c = X[:, self.model.discs].reshape(-1, 2)
        pg, dpg, pd, dpd = region_histograms(
            self.Q, np.repeat(fi, G), a, b, np.tile(self.hh, K), self.alpha,
            np.tile(self.stride[:G], K), np.repeat(fi, D), c, np.tile(self.rad, K),
            np.tile(self.stride[G:], K), M, jacobian)
        p[:, :G] = pg.reshape(K, G, M)
        p[:, G:] = pd.reshape(K, D, M)
        if jacobian:
            dp = np.zeros((K, R, M, 4))
            dp[:, :G] = dpg.reshape(K, G, M, 4)
            dp[:, G:, :, :2] = dpd.reshape(K, D, M, 2)
        sp_ = np.sqrt(p + EPS)
        f = (sp_ - np.sqrt(H + EPS)) * self.scale
        z = np.sum(f * f, axis=2)
        cost = np.sum(weight * np.log1p(z), axis=1)
        if not jacobian:
            return cost, None, None
        # robust Gauss-Newton: gradient 2 rho' J^T f, matrix 2 rho' J^T J
        rp = weight / (1.0 + z)                                        # (K, R)
        J = (self.scale / (2.0 * sp_))[..., None] * dp                 # (K, R, M, 4)
        Jt = J.transpose(0, 1, 3, 2)
        gr = 2.0 * rp[..., None] * (Jt @ f[..., None])[..., 0]         # (K, R, 4)
        Hr = 2.0 * rp[..., None, None] * (Jt @ J)                      # (K, R, 4, 4)
        n = self.n
        offs = np.arange(K)[:, None]
        g = np.bincount((offs * n + self._gi).reshape(-1),
                        weights=gr.reshape(K, -1)[:, self._gsel].reshape(-1),
                        minlength=K * n).reshape(K, n)
        Hm = np.bincount((offs * n * n + self._hi).reshape(-1),
                         weights=Hr.reshape(K, -1)[:, self._hsel].reshape(-1),
                         minlength=K * n * n).reshape(K, n, n)
        return cost, g, Hm


def _track_both(fp, uv0, uv1, templates, T, lam, iters, predict=None, every=1):
    """Follow the points forward from key 0 and backward from key T at the same time.

    The two passes are independent problems stacked in one evaluation (half
    the calls).  ``predict(frame_from, frame_to, X)`` (optional) gives the
    displacement of points ``X`` between two frames (local flow; NaN where it
    cannot); otherwise, and where it fails, the prediction is constant
    velocity, starting from the keyframes' mean velocity.  Only every
    ``every``-th frame is solved (and the last before the far keyframe); the
    others are interpolated.  Returns ``fwd, bwd (T-1, P, 2)`` at frames
    ``1..T-1``.
    """
    P = uv0.shape[0]
    fwd = np.empty((T - 1, P, 2))
    bwd = np.empty((T - 1, P, 2))
    cur = np.stack([uv0, uv1]).astype(float)
    velocity = np.stack([uv1 - uv0, uv0 - uv1]) / T        # per frame, each pass's direction
    h0, h1 = templates
    weight = np.ones((2, fp.G + fp.D))
    eye = np.eye(fp.n)
    visits = list(range(every, T, every))
    if visits[-1] != T - 1:
        visits.append(T - 1)
    last = 0
    for i in visits:
        dt = i - last
        fi = np.array([i, T - i])
        beta = (fi / T)[:, None, None]
        H = (1 - beta) * h0[None] + beta * h1[None]
        pred = cur + dt * velocity
        if predict is not None:
            moved = np.stack([predict(last, i, cur[0]), predict(T - last, T - i, cur[1])])
            ok = np.isfinite(moved).all(axis=2)
            pred[ok] = cur[ok] + moved[ok]
        x = pred.copy()
        mu = np.full(2, 1e-3)
        c, g, Hm = fp.evaluate(fi, x, H, weight)
        done = np.zeros(2, bool)
        for it in range(iters):
            grad = g + 2.0 * lam * (x - pred).reshape(2, -1)
            A = Hm + 2.0 * lam * eye
            A = A + mu[:, None, None] * (np.diagonal(A, axis1=1, axis2=2)[:, :, None] * eye)
            step = -np.linalg.solve(A, grad[..., None])[..., 0].reshape(2, P, 2)
            step[done] = 0.0
            xn = x + step
            last_step = it == iters - 1
            # after the last step only the cost decides: no derivatives
            cn, gn, Hn = fp.evaluate(fi, xn, H, weight, jacobian=not last_step)
            better = (cn + lam * np.sum((xn - pred) ** 2, axis=(1, 2))
                      < c + lam * np.sum((x - pred) ** 2, axis=(1, 2))) & ~done
            x[better], c[better] = xn[better], cn[better]
            if not last_step:
                g[better], Hm[better] = gn[better], Hn[better]
            mu = np.where(better, np.maximum(mu / 3.0, 1e-6), mu * 4.0)
            done |= better & (np.max(np.abs(step), axis=(1, 2)) < 0.05)
            if done.all():
                break
        fwd[i - 1] = x[0]
        bwd[T - i - 1] = x[1]
        velocity = (x - cur) / dt
        cur, last = x, i
    if every > 1:
        t = np.arange(T + 1, dtype=float)
        done_f = np.array([0] + visits)
        done_b = np.array([T] + [T - v for v in visits])[::-1]
        full_f = np.concatenate([uv0[None], fwd])                # rows 0..T-1
        full_b = np.concatenate([bwd, uv1[None]])                # rows 1..T
        for p in range(P):
            for k in range(2):
                fwd[:, p, k] = np.interp(t[1:T], done_f, full_f[done_f, p, k])
                bwd[:, p, k] = np.interp(t[1:T], done_b, full_b[done_b - 1, p, k])
    return fwd, bwd


def sequential_guess(Q, model, uv0, uv1, templates, half_height, radius, stride, alpha,
                     sigma, lam=0.002, iters=3, gray=None, every=1):
    """Forward and backward frame-by-frame kernel tracks, blended.

    Parameters
    ----------
    Q : ndarray (T+1, H, W) uint8
    model : TrackModel
    uv0, uv1 : ndarray (P, 2)
        The points at the two keyframes.
    templates : ndarray (2, R, M)
        Keyframe histograms of the regions.
    half_height : ndarray (G,), radius : ndarray (D,), stride : ndarray (R,) int
        Region sizes (mid-segment values are fine) and sampling steps.
    alpha, sigma : float
        As in :class:`.segment.TrackOptions`.
    lam : float
        Weight (per px^2) of the constant-velocity prior.
    iters : int
        Levenberg-Marquardt iterations per frame.
    every : int
        Solve every ``every``-th frame only (interpolating the others).
    gray : sequence of ndarray (H, W) uint8, optional
        The frames in gray levels: each frame's prediction is then the local
        Lucas-Kanade flow of the points rather than constant velocity (a
        fast-moving body outruns a constant-velocity guess at the start).

    Returns
    -------
    ndarray (T+1, P, 2)
    """
    T = Q.shape[0] - 1
    M = templates.shape[2]
    fp = _FrameProblem(Q, model, half_height, radius, stride, alpha, sigma, M)
    predict = None
    if gray is not None:
        def predict(a, b, X):
            # a crop around the points themselves: the pyramids are built
            # on it, and their cost grows with its area
            crop, origin = flow.crop_frames([gray[a], gray[b]], X)
            return flow.displacement(crop[0], crop[1], X - origin)

    fwd, bwd = _track_both(fp, np.asarray(uv0, float), np.asarray(uv1, float), templates, T,
                           lam, iters, predict, every)
    w = (np.arange(1, T) / T)[:, None, None]
    out = np.empty((T + 1,) + uv0.shape)
    out[0] = uv0
    out[-1] = uv1
    out[1:-1] = (1 - w) * fwd + w * bwd
    return out, fwd, bwd
