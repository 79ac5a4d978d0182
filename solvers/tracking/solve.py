"""Bounded Levenberg-Marquardt with a sparse direct step, for the segment problem.

``scipy.optimize.least_squares(method="trf", tr_solver="lsmr")`` spent most of
its time in ``lsmr`` (about 13 iterations of up to 40 products with the
Jacobian and its transpose, each through several Python wrappers) and still
took only a rough step.  The segment's normal matrix ``J^T J`` is small
(a few hundred unknowns) and narrow: the unknowns of a frame couple only
with those of the two frames either side (second-difference smoothness, flow
steps), so its factorisation is cheap and gives the exact damped
Gauss-Newton step.  With exact steps the solve also needs fewer evaluations.

The method is Levenberg-Marquardt with Marquardt's scaling (the damping is
``mu diag(J^T J)``, the counterpart of ``x_scale="jac"``) and Nielsen's
update of ``mu``.  Bounds (the template weights ``beta`` in ``[0, 1]``) are
handled by projection: a variable on a bound whose gradient pushes it out
is held for the step (an active set), and the step is clipped to the box.
The damped system is solved by a banded Cholesky factorisation after a
reverse Cuthill-McKee ordering (:class:`_Band`; a general sparse LU where
the band is wide).
Termination follows ``least_squares``: ``ftol`` on the relative decrease of
the cost, ``xtol`` on the relative step, ``max_nfev`` evaluations.
"""

from dataclasses import dataclass

import numpy as np
import scipy.linalg as sl
import scipy.sparse as sp
import scipy.sparse.linalg as spl
from scipy.sparse.csgraph import reverse_cuthill_mckee

__all__ = ["LMResult", "levenberg_marquardt"]


class _Band:
    """Solves with ``K A K + diag(damp)`` (``K = diag(keep)``) for one sparsity pattern of ``A``.

    The unknowns are reordered once by reverse Cuthill-McKee: a segment's
    normal matrix then has a band of a few dozen (frames couple only with
    their neighbours), and a banded Cholesky factorisation costs a fraction
    of a general sparse LU.  A pattern whose band stays wide (more than a
    quarter of the unknowns) is solved with ``splu`` instead.
    """

    def __init__(self, A, n):
        self.n = n
        pattern = sp.csr_matrix((np.ones(len(A.data)), (A.row, A.col)), shape=(n, n))
        self.perm = np.asarray(reverse_cuthill_mckee(pattern, symmetric_mode=True), np.int64)
        self.inv = np.empty(n, np.int64)
        self.inv[self.perm] = np.arange(n)
        r, c = self.inv[A.row], self.inv[A.col]
        self.u = int(np.max(np.abs(r - c), initial=0))
        self.banded = self.u < max(n // 4, 1)

    def solve(self, A, keep, damp, b):
        if not self.banded:
            K = sp.diags(keep)
            M = (K @ A.tocsc() @ K + sp.diags(damp)).tocsc()
            return spl.splu(M).solve(b)
        r, c = self.inv[A.row], self.inv[A.col]
        upper = r <= c
        u = self.u
        ab = np.zeros((u + 1, self.n))
        ab[u + r[upper] - c[upper], c[upper]] = (A.data * keep[A.row] * keep[A.col])[upper]
        ab[u] += damp[self.perm]
        cb = sl.cholesky_banded(ab, lower=False, check_finite=False)
        out = np.empty(self.n)
        out[self.perm] = sl.cho_solve_banded((cb, False), b[self.perm], check_finite=False)
        return out


@dataclass
class LMResult:
    """Outcome of :func:`levenberg_marquardt` (the fields of ``least_squares``'s result used here).

    Attributes
    ----------
    x : ndarray (n,)
    cost : float
        ``0.5 |r(x)|^2``.
    status : int
        0: the evaluation budget ran out; 2: ``ftol``; 3: ``xtol``;
        4: the gradient vanished (nothing to improve).
    message : str
    nfev : int
    """

    x: np.ndarray
    cost: float
    status: int
    message: str
    nfev: int


_MESSAGES = {
    0: "the maximum number of function evaluations is exceeded",
    2: "ftol termination condition is satisfied",
    3: "xtol termination condition is satisfied",
    4: "the gradient is zero: nothing to improve",
}


def levenberg_marquardt(fun, jac, x0, bounds, max_nfev=20, xtol=1e-4, ftol=1e-4, mu0=1e-3):
    """Minimise ``0.5 |fun(x)|^2`` subject to ``lower <= x <= upper``.

    Parameters
    ----------
    fun : callable ``x -> (m,)``
    jac : callable ``x -> sparse (m, n)``
        Called right after ``fun`` at the same point (a problem that computes
        both at once caches them).
    x0 : ndarray (n,)
        Start; clipped into the bounds.
    bounds : tuple of two ndarray (n,)
        ``(lower, upper)``, infinite where unbounded.
    max_nfev : int
        Budget of evaluations of ``fun`` (the start included).
    xtol, ftol : float
        As in ``scipy.optimize.least_squares``.
    mu0 : float
        Initial damping, relative to the diagonal of ``J^T J``.

    Returns
    -------
    LMResult
    """
    lo, hi = (np.asarray(b, float) for b in bounds)
    x = np.clip(np.asarray(x0, float), lo, hi)
    n = len(x)
    r = fun(x)
    J = sp.csr_matrix(jac(x))
    cost = 0.5 * float(r @ r)
    nfev = 1
    mu = mu0
    nu = 2.0
    status = 0
    need_matrix = True
    band = None
    while nfev < max_nfev:
        if need_matrix:
            A = (J.T @ J).tocoo()
            g = J.T @ r
            diag = np.zeros(n)
            on = A.row == A.col
            np.add.at(diag, A.row[on], A.data[on])
            # Marquardt scaling; a floor keeps unobserved unknowns regular
            scale = np.maximum(diag, 1e-8 * max(diag.max(initial=0.0), 1e-12))
            if band is None:
                band = _Band(A, n)
            need_matrix = False
        active = ((x <= lo) & (g > 0)) | ((x >= hi) & (g < 0))
        if not np.any(g[~active]):
            status = 4
            break
        keep = (~active).astype(float)
        damp = mu * scale * keep + active
        try:
            step = -band.solve(A, keep, damp, keep * g)
        except (RuntimeError, np.linalg.LinAlgError):       # singular: more damping
            mu *= nu
            nu *= 2.0
            continue
        x_new = np.clip(x + step, lo, hi)
        s = x_new - x
        predicted = -(g @ s + 0.5 * s @ (A @ s))
        r_new = fun(x_new)
        nfev += 1
        cost_new = 0.5 * float(r_new @ r_new)
        actual = cost - cost_new
        rho = actual / predicted if predicted > 0 else -1.0
        small_step = np.linalg.norm(s) <= xtol * (xtol + np.linalg.norm(x))
        if rho > 0:
            x, r, cost = x_new, r_new, cost_new
            J = sp.csr_matrix(jac(x))
            need_matrix = True
            mu *= max(1.0 / 3.0, 1.0 - (2.0 * rho - 1.0) ** 3)
            nu = 2.0
            if actual < ftol * max(cost + actual, 1e-300):
                status = 2
                break
            if small_step:
                status = 3
                break
        else:
            mu *= nu
            nu *= 2.0
            if small_step:
                status = 3
                break
    return LMResult(x=x, cost=cost, status=status, message=_MESSAGES[status], nfev=nfev)
