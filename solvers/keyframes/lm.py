"""A small Levenberg–Marquardt least-squares solver on normal equations, with box bounds.

The keyframe problems have a few hundred unknowns; their callers assemble
the normal equations ``A = J^T J``, ``g = J^T r`` block by block (one block per
keyframe, a few shared columns), far cheaper than forming a sparse ``J`` and
letting a generic trust-region solver factorise it.  The damped system
``(A + lambda D) dx = -g`` (``D`` the diagonal of ``A``: Marquardt's scaling) is
solved either densely (Cholesky) or, for a :class:`BlockArrow` matrix
(per-keyframe blocks coupled only to their neighbours and to the shared
parameters), by a banded Cholesky factorisation of the keyframe part and a
Schur complement on the shared parameters.  Bounds are handled by an active
set: variables at a bound whose gradient pushes outwards are held for the
step, and a variable the step would carry across a bound is stopped on it
and the step solved again for the others.
"""

from dataclasses import dataclass

import numpy as np
from scipy.linalg import LinAlgError, cho_factor, cho_solve
from scipy.linalg.lapack import dpbtrf, dpotrf, dpotrs, dtbtrs

__all__ = ["BlockArrow", "LMResult", "least_squares", "normal_equations"]


@dataclass
class LMResult:
    """Outcome of :func:`least_squares`.

    Attributes
    ----------
    x : ndarray
    cost : float
        ``0.5 * |r|^2`` at ``x``.
    A : ndarray
        ``J^T J`` at ``x`` (for covariances).
    iterations : int
        Steps tried (accepted or not).
    status : str
        ``"converged"`` or ``"max_iterations"``.
    message : str
    """

    x: np.ndarray
    cost: float
    A: np.ndarray
    iterations: int
    status: str
    message: str


def normal_equations(r, J):
    """``(0.5 |r|^2, J^T r, J^T J)`` of a residual and a (dense or sparse) Jacobian."""
    if hasattr(J, "toarray"):
        A = (J.T @ J).toarray()
        g = np.asarray(J.T @ r).ravel()
    else:
        A = J.T @ J
        g = J.T @ r
    return 0.5 * float(r @ r), g, A


class BlockArrow:
    """Symmetric matrix of K diagonal blocks, their neighbours' couplings and shared rows.

    ``A = [[T, C], [C^T, S]]`` with ``T`` block-tridiagonal (``D[k]`` on the
    diagonal, ``E[k] = T[k + 1, k]`` below it; ``E`` may be None: no
    coupling), ``C`` the keyframe-shared blocks stacked, ``S`` the shared
    block.  Unknowns are ordered ``[x_0, ..., x_{K-1}, shared]``.

    Parameters
    ----------
    D : ndarray (K, m, m)
    E : ndarray (K - 1, m, m) or None
    C : ndarray (K, m, ns)
    S : ndarray (ns, ns)

    The blocks may be edited until the first :meth:`solve`, not after.
    """

    def __init__(self, D, E, C, S):
        self.D, self.E, self.C, self.S = D, E, C, S
        self._band = None         # band storage of T, made at the first solve
        self.K, self.m = D.shape[:2]
        self.ns = S.shape[0]
        self.n = self.K * self.m + self.ns
        self.shape = (self.n, self.n)

    def diagonal(self):
        return np.concatenate([np.diagonal(self.D, axis1=1, axis2=2).ravel(), np.diag(self.S)])

    def matvec(self, x):
        K, m = self.K, self.m
        xq = x[:K * m].reshape(K, m)
        xs = x[K * m:]
        yq = np.einsum("kij,kj->ki", self.D, xq) + self.C @ xs
        if self.E is not None:
            yq[1:] += np.einsum("kij,kj->ki", self.E, xq[:-1])
            yq[:-1] += np.einsum("kji,kj->ki", self.E, xq[1:])
        ys = np.einsum("kis,ki->s", self.C, xq) + self.S @ xs
        return np.concatenate([yq.ravel(), ys])

    def dense(self):
        """The full matrix (n, n)."""
        K, m, nq = self.K, self.m, self.K * self.m
        A = np.zeros((self.n, self.n))
        for k in range(K):
            A[k * m:(k + 1) * m, k * m:(k + 1) * m] = self.D[k]
            if self.E is not None and k + 1 < K:
                A[(k + 1) * m:(k + 2) * m, k * m:(k + 1) * m] = self.E[k]
                A[k * m:(k + 1) * m, (k + 1) * m:(k + 2) * m] = self.E[k].T
        Cf = self.C.reshape(nq, self.ns)
        A[:nq, nq:] = Cf
        A[nq:, :nq] = Cf.T
        A[nq:, nq:] = self.S
        return A

    def solve(self, damping, rhs, fixed=None):
        """Solve ``(A + diag(damping)) x = rhs`` with the ``fixed`` unknowns' rows and columns
        replaced by the identity's (so ``x[fixed] = rhs[fixed]``).

        A banded Cholesky factorisation (LAPACK ``dpbtrf``) of the keyframe
        part, then the Schur complement on the shared unknowns.
        """
        ns, nq = self.ns, self.K * self.m
        # The band of T is gathered once per matrix (the damping and the held
        # unknowns change from solve to solve, the blocks do not), its
        # unknowns reordered within each block (``order``: band position ->
        # unknown) to narrow the band.
        if self._band is None:
            self._order, self._band = _band(self.D, self.E)
        order = self._order
        # Fortran order throughout: LAPACK would copy C-ordered arrays first
        ab = self._band.copy(order="F")
        ab[0] += damping[order]
        Cf, S = self.C.reshape(nq, ns)[order], self.S + np.diag(damping[nq:])
        rq = rhs[order]
        if fixed is not None and fixed.any():
            keep = (~fixed).astype(float)
            kq, ks = keep[order], keep[nq:]
            # ab[r, j] = T[j + r, j]: zero it where unknown j or j + r is held
            nb = ab.shape[0]
            pad = np.zeros(nq + nb - 1)
            pad[:nq] = kq
            ab *= np.lib.stride_tricks.as_strided(pad, (nb, nq), (pad.strides[0],) * 2) * kq
            ab[0] += 1.0 - kq
            Cf = Cf * (kq[:, None] * ks[None, :])
            S = S * np.outer(ks, ks) + np.diag(1.0 - ks)
        Lb, info = dpbtrf(ab, lower=1, overwrite_ab=1)
        if info != 0:
            raise LinAlgError(f"keyframe blocks not positive definite (dpbtrf info {info})")
        # with T = L L^T: W = L^-1 [C, r_q], Schur S - W_C^T W_C, then L^-T back
        B = np.empty((nq, ns + 1), order="F")
        B[:, :ns] = Cf
        B[:, ns] = rq
        W, info = dtbtrs(Lb, B, uplo="L", overwrite_b=1)
        if info != 0:
            raise LinAlgError(f"banded triangular solve failed (dtbtrs info {info})")
        WC, wr = W[:, :ns], W[:, ns]
        # LAPACK directly: what cho_factor / cho_solve call, without their checks
        Ls, info = dpotrf(S - WC.T @ WC, lower=0, clean=0, overwrite_a=1)
        if info != 0:
            raise LinAlgError(f"Schur complement not positive definite (dpotrf info {info})")
        xs, info = dpotrs(Ls, rhs[nq:] - WC.T @ wr, lower=0, overwrite_b=1)
        if info != 0:
            raise LinAlgError(f"Schur complement solve failed (dpotrs info {info})")
        xb, info = dtbtrs(Lb, (wr - WC @ xs)[:, None], uplo="L", trans="T")
        x = np.empty(self.n)
        x[order] = xb[:, 0]
        x[nq:] = xs
        return x


_BAND_INDEX = {}


def _band_index(K, m, perm, nc):
    """Gather/scatter indices from the blocks to LAPACK's lower band storage.

    Within each block the unknowns are taken in the order ``perm``, whose
    last ``nc`` are the only ones coupled to the neighbouring blocks; the
    band is then ``m - 1 + nc`` wide below the diagonal (``m - 1`` uncoupled).
    """
    key = (K, m, perm.tobytes(), nc)
    if key not in _BAND_INDEX:
        i, j = np.tril_indices(m)                     # band positions within a block, i >= j
        k = np.repeat(np.arange(K), len(i))
        di = (k, np.tile(perm[i], K), np.tile(perm[j], K))
        dband = (np.tile(i - j, K), k * m + np.tile(j, K))
        eidx = eband = None
        if nc and K > 1:
            c = np.arange(m - nc, m)
            i2, j2 = (a.ravel() for a in np.meshgrid(c, c, indexing="ij"))
            k2 = np.repeat(np.arange(K - 1), len(i2))
            eidx = (k2, np.tile(perm[i2], K - 1), np.tile(perm[j2], K - 1))
            # row (k + 1) m + i, column k m + j: band row m + i - j
            eband = (m + np.tile(i2 - j2, K - 1), k2 * m + np.tile(j2, K - 1))
        order = (np.arange(K)[:, None] * m + perm[None, :]).ravel()
        _BAND_INDEX[key] = (order, di, dband, eidx, eband)
    return _BAND_INDEX[key]


def _band(D, E):
    """``(order, ab)``: the block-tridiagonal part in lower band storage, unknowns ``order``.

    The unknowns that couple to a neighbouring block (the stationary contacts'
    legs and root) go last in each block: 18 of 37 in the keyframe problem,
    a band of 54 instead of 73 (the factorisation costs the square).
    """
    K, m = D.shape[:2]
    coupled = np.zeros(m, bool)
    if E is not None and K > 1:
        nz = E != 0
        coupled = nz.any(axis=(0, 1)) | nz.any(axis=(0, 2))
    perm = np.concatenate([np.flatnonzero(~coupled), np.flatnonzero(coupled)])
    nc = int(coupled.sum())
    order, di, dband, eidx, eband = _band_index(K, m, perm, nc)
    ab = np.zeros((m + nc, K * m))
    ab[dband] = D[di]
    if eidx is not None:
        ab[eband] = E[eidx]
    return order, ab


def _solve(M, b):
    try:
        return cho_solve(cho_factor(M, check_finite=False), b, check_finite=False)
    except (LinAlgError, ValueError):
        return np.linalg.lstsq(M, b, rcond=None)[0]


def _bounded_step(A, g, damping, x, lower, upper, rounds=6):
    """Damped Gauss–Newton step inside the box.

    Variables at a bound that the gradient pushes outwards stay there; a
    variable the step would carry across a bound is stopped on it and the
    step re-solved for the others (a few rounds of this active-set update).
    """
    if isinstance(A, BlockArrow):
        return _bounded_step_blocks(A, g, damping, x, lower, upper, rounds)
    n = x.size
    M = A + np.diag(damping)
    fixed = ((x <= lower) & (g > 0)) | ((x >= upper) & (g < 0))
    d_fixed = np.zeros(n)
    step = np.zeros(n)
    for _ in range(rounds):
        free = ~fixed
        step = d_fixed.copy()
        if free.any():
            rhs = -g[free] - M[np.ix_(free, fixed)] @ d_fixed[fixed] if fixed.any() else -g[free]
            step[free] = _solve(M[np.ix_(free, free)], rhs)
        over = free & ((x + step < lower) | (x + step > upper))
        if not over.any():
            return step
        d_fixed[over] = np.clip(x[over] + step[over], lower[over], upper[over]) - x[over]
        fixed = fixed | over
    return np.clip(x + step, lower, upper) - x


def _bounded_step_blocks(A, g, damping, x, lower, upper, rounds):
    """:func:`_bounded_step` for a :class:`BlockArrow`: the held unknowns' rows and columns
    become the identity's, which keeps the block structure for the factorisation."""
    fixed = ((x <= lower) & (g > 0)) | ((x >= upper) & (g < 0))
    d_fixed = np.zeros(x.size)
    step = d_fixed
    for _ in range(rounds):
        # d_fixed is zero on the free unknowns, so M[free, fixed] d_fixed = (A d_fixed)[free]
        rhs = -g - A.matvec(d_fixed) if d_fixed.any() else -g
        rhs = np.where(fixed, d_fixed, rhs)
        try:
            step = A.solve(damping, rhs, fixed)
        except (LinAlgError, ValueError):
            M = A.dense() + np.diag(damping)
            M[fixed, :] = 0.0
            M[:, fixed] = 0.0
            M[fixed, fixed] = 1.0
            step = np.linalg.lstsq(M, rhs, rcond=None)[0]
        over = ~fixed & ((x + step < lower) | (x + step > upper))
        if not over.any():
            return step
        d_fixed = d_fixed.copy()
        d_fixed[over] = np.clip(x[over] + step[over], lower[over], upper[over]) - x[over]
        fixed = fixed | over
    return np.clip(x + step, lower, upper) - x


def least_squares(fun, x0, lower=None, upper=None, max_iter=50, ftol=1e-6, atol=1e-6, xtol=1e-9,
                  lam0=1e-4, callback=None, backtrack=False):
    """Minimise a sum of squares within ``lower <= x <= upper``.

    Parameters
    ----------
    fun : callable
        ``fun(x, normal)``: with ``normal`` False return the cost
        ``0.5 |r|^2``; with True return ``(cost, g, A)``, the gradient ``J^T r``
        and the Gauss–Newton matrix ``J^T J`` (dense, or a :class:`BlockArrow`).
    x0 : ndarray (n,)
    lower, upper : ndarray (n,), optional
        Bounds (may be infinite).
    max_iter : int
        Steps allowed (accepted or rejected).
    ftol, atol : float
        Stop when an accepted step lowers the cost by less than
        ``ftol * cost + atol``.
    xtol : float
        Stop when a step is below ``xtol * (|x| + xtol)``.
    lam0 : float
        Initial damping relative to the diagonal of ``A``.
    callback : callable, optional
        ``callback(iteration, x, cost)``; returning True stops the solve.
    backtrack : bool
        Before a rejected step raises the damping, try half of it (one cost
        evaluation); taken when it lowers the cost.

    Returns
    -------
    LMResult
    """
    x = np.asarray(x0, float).copy()
    n = x.size
    lower = np.full(n, -np.inf) if lower is None else np.asarray(lower, float)
    upper = np.full(n, np.inf) if upper is None else np.asarray(upper, float)
    x = np.clip(x, lower, upper)
    cost, g, A = fun(x, True)
    lam, nu = lam0, 2.0
    status, message = "max_iterations", f"stopped after {max_iter} iterations"
    it = 0
    while it < max_iter:
        it += 1
        diag = A.diagonal().copy()
        D = np.maximum(diag, 1e-9 * max(float(diag.max()), 1e-12))
        step = _bounded_step(A, g, lam * D, x, lower, upper)
        x_new = x + step
        if not np.all(np.isfinite(step)):
            lam *= nu
            nu *= 2.0
            continue
        cost_new = fun(x_new, False)
        pred = -(g @ step) - 0.5 * float(step @ _matvec(A, step))
        actual = cost - cost_new
        if backtrack and not (pred > 0 and actual > 0 and np.isfinite(cost_new)):
            # Half the step (inside the box too: the box is convex) costs one
            # cost evaluation, a larger damping a factorisation and a cost
            # evaluation.  Most rejected steps overshoot where a hinge or a
            # joint limit becomes active; half of them then lowers the cost.
            half = 0.5 * step
            cost_half = fun(x + half, False)
            if cost - cost_half > 0 and np.isfinite(cost_half):
                step, x_new, cost_new = half, x + half, cost_half
                pred = -(g @ step) - 0.5 * float(step @ _matvec(A, step))
                actual = cost - cost_new
        if pred > 0 and actual > 0 and np.isfinite(cost_new):
            rho = actual / pred
            small_f = actual < ftol * cost + atol
            small_x = np.linalg.norm(step) < xtol * (np.linalg.norm(x) + xtol)
            x = x_new
            cost, g, A = fun(x, True)
            lam *= max(1.0 / 3.0, 1.0 - (2.0 * rho - 1.0) ** 3)
            nu = 2.0
            if callback is not None and callback(it, x, cost):
                status, message = "stopped", "stopped by the callback"
                break
            if small_f or small_x:
                status, message = "converged", "relative cost decrease below tolerance"
                break
        else:
            if np.linalg.norm(step) < xtol * (np.linalg.norm(x) + xtol) or lam > 1e10:
                status, message = "converged", "no further decrease possible"
                break
            lam *= nu
            nu *= 2.0
    return LMResult(x, cost, A.dense() if isinstance(A, BlockArrow) else A, it, status, message)


def _matvec(A, v):
    return A.matvec(v) if isinstance(A, BlockArrow) else A @ v
