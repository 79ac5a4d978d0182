"""Step 2: the constrained keyframe problem in the skeleton model's coordinates.

Paper §4, second step: with the depth signs fixed, minimise the full energy
subject to the direction constraints, from the poses built on the image rays.
We pose it directly over the skeleton model's 37 generalised coordinates per
keyframe and the shared parameters (bone lengths, camera, soles, scale):

* the rigid-body and symmetry terms then hold exactly (paired bones share a
  length, the pelvis is the hips' midpoint), so the key poses are exactly
  representable, as the physics interpolation needs;
* the joint limits are bounds (a knee never bends backwards);
* the direction constraints are exact-penalty hinges.

The start is the inverse kinematics of the rays' poses, clipped into the
limits.  The forward kinematics and its Jacobian are the skeleton's casadi
model, evaluated for all keyframes at once.
"""

from functools import lru_cache

import numpy as np

from .. import names
from ..skeleton import DOF_LOWER, DOF_NAMES, DOF_UPPER, N_DOFS, casadi_fk_function
from ..skeleton.ik import inverse_kinematics
from .lm import BlockArrow, least_squares
from .problem import BONE_GROUP, N_GROUPS

__all__ = ["fk_with_jacobian", "fk_points", "fit_skeleton", "held_focal_bounds", "refine_focal", "initial_q"]

N_POINTS = len(names.POINTS)
N_BONES = len(names.BONES)
# A very weak pull to the start keeps directions the images leave free put
# (a straight limb's twist) without biasing anything the images see.
SIGMA_Q = 100.0
# The thorax's turn about the back is not seen: the clavicles and the neck
# take any back twist back.  Equal protraction of the two clavicles (the
# skeleton's inverse-kinematics convention) removes that null direction.
SIGMA_PROTRACT = 0.1
# Nor is the pelvis's tilt about the hip axis: root pitch, lumbar and hip
# flexion trade off.  The inverse kinematics puts the trunk's lean in the
# pelvis (back.flex = 0); the fit keeps that convention.
SIGMA_BACK_FLEX = 0.01
_PROT_L = DOF_NAMES.index("clavicle.L.protract")
_PROT_R = DOF_NAMES.index("clavicle.R.protract")
# (17, N_GROUPS): bone b -> its length group
_GROUP_SUM = (BONE_GROUP[:, None] == np.arange(N_GROUPS)[None, :]).astype(float)


@lru_cache(maxsize=None)
def _functions():
    import casadi as ca
    fk = casadi_fk_function()
    q = ca.SX.sym("q", N_DOFS)
    L = ca.SX.sym("L", N_BONES)
    P = ca.reshape(fk(q, L), -1, 1)
    J = ca.densify(ca.jacobian(P, ca.vertcat(q, L)))
    return (ca.Function("fk_jac", [q, L], [P, J], ["q", "lengths"], ["points", "jacobian"]),
            ca.Function("fk", [q, L], [P], ["q", "lengths"], ["points"]))


@lru_cache(maxsize=None)
def _mapped(K):
    fj, f = _functions()
    return fj.map(K), f.map(K)


def fk_with_jacobian(q, lengths):
    """Points and their Jacobian for K poses (casadi model).

    Parameters
    ----------
    q : ndarray (K, N_DOFS)
    lengths : ndarray (17,)

    Returns
    -------
    X : ndarray (K, 18, 3)
    J : ndarray (K, 54, N_DOFS + 17)
        ``d X[k].ravel() / d [q[k], lengths]``.
    """
    K = q.shape[0]
    # Evaluated into numpy buffers: converting the casadi result (DM.full)
    # cost twice the evaluation itself.  casadi's storage is column-major, so
    # a C-ordered (K, n) array is the (n, K) matrix the mapped function takes.
    buf, run = _mapped(K)[0].buffer()
    q_in = np.ascontiguousarray(q, float)
    L_in = np.ascontiguousarray(np.broadcast_to(np.asarray(lengths, float), (K, N_BONES)))
    X = np.empty((K, N_POINTS, 3))
    J = np.empty((K, N_DOFS + N_BONES, 3 * N_POINTS))
    buf.set_arg(0, memoryview(q_in))
    buf.set_arg(1, memoryview(L_in))
    buf.set_res(0, memoryview(X.reshape(-1)))
    buf.set_res(1, memoryview(J.reshape(-1)))
    run()
    return X, J.transpose(0, 2, 1)


def fk_points(q, lengths):
    """Points (K, 18, 3) of K poses (casadi model, no derivatives)."""
    K = q.shape[0]
    # into a numpy buffer, as fk_with_jacobian
    buf, run = _mapped(K)[1].buffer()
    q_in = np.ascontiguousarray(q, float)
    L_in = np.ascontiguousarray(np.broadcast_to(np.asarray(lengths, float), (K, N_BONES)))
    X = np.empty((K, N_POINTS, 3))
    buf.set_arg(0, memoryview(q_in))
    buf.set_arg(1, memoryview(L_in))
    buf.set_res(0, memoryview(X.reshape(-1)))
    run()
    # laid out as the casadi matrix's transpose (DM.full().T) was: einsum's
    # sums over the points follow the memory order, and a different one moves
    # the keyframe results in their last bits (the sign choices amplify that)
    return np.asfortranarray(X.reshape(K, -1)).reshape(K, N_POINTS, 3)


def initial_q(X):
    """Joint angles of points (K, 18, 3), clipped into the joint limits."""
    return inverse_kinematics(X, clip_to_limits=True)


def _objective(energy, q_anchor, pose_prior):
    """``fun(x, normal)`` of step 2 for :func:`~.lm.least_squares`: the energy plus the
    weak pull to ``q_anchor``, the gauge priors and the pose prior."""
    K = energy.K
    ns = energy.layout.n
    nq = K * N_DOFS
    lsl = energy.layout.lengths
    w_dof = np.full(N_DOFS, 1.0 / SIGMA_Q ** 2)
    w_dof[DOF_NAMES.index("back.flex")] = 1.0 / SIGMA_BACK_FLEX ** 2
    w_anchor = np.tile(w_dof, K)
    H_pose = pose_prior.hessian_block() if pose_prior is not None else None

    def fun(x, normal):
        q = x[:nq].reshape(K, N_DOFS)
        s = x[nq:]
        L = np.exp(s[lsl])[BONE_GROUP]
        dq = (q - q_anchor).ravel()
        dp = (q[:, _PROT_L] - q[:, _PROT_R]) / SIGMA_PROTRACT
        anchor = 0.5 * float(np.sum(w_anchor * dq * dq)) + 0.5 * float(dp @ dp)
        if pose_prior is not None:
            anchor += pose_prior.cost(q)
        if not normal:
            return energy.cost(fk_points(q, L), s) + anchor
        X, JX = fk_with_jacobian(q, L)
        dXds = np.zeros((K, 3 * N_POINTS, ns))
        # d/d log(group length) = sum over the group's bones of dX/dL_b * L_b
        # (a product with the 0/1 group matrix: the same one or two terms summed)
        dXds[:, :, lsl] = (JX[:, :, N_DOFS:] * L) @ _GROUP_SUM
        cost, g_, A = energy.normal_blocks(X, JX[:, :, :N_DOFS], dXds, s)
        g_[:nq] += w_anchor * dq
        if pose_prior is not None:
            g_[:nq] += pose_prior.gradient(q).ravel()
        iL = np.arange(K) * N_DOFS + _PROT_L
        iR = np.arange(K) * N_DOFS + _PROT_R
        wp = 1.0 / SIGMA_PROTRACT
        g_[iL] += dp * wp
        g_[iR] -= dp * wp
        if isinstance(A, BlockArrow):
            D = A.D
            ii = np.arange(N_DOFS)
            D[:, ii, ii] += w_anchor.reshape(K, N_DOFS)
            if H_pose is not None:
                D += H_pose
            D[:, _PROT_L, _PROT_L] += wp * wp
            D[:, _PROT_R, _PROT_R] += wp * wp
            D[:, _PROT_L, _PROT_R] -= wp * wp
            D[:, _PROT_R, _PROT_L] -= wp * wp
        else:
            idx = np.arange(nq)
            A[idx, idx] += w_anchor
            if H_pose is not None:
                for k in range(K):
                    A[k * N_DOFS:(k + 1) * N_DOFS, k * N_DOFS:(k + 1) * N_DOFS] += H_pose
            A[iL, iL] += wp * wp
            A[iR, iR] += wp * wp
            A[iL, iR] -= wp * wp
            A[iR, iL] -= wp * wp
        return cost + anchor, g_, A

    return fun


def fit_skeleton(energy, q0, shared0, max_iter=30, shared_lower=None, shared_upper=None,
                 ftol=1e-9, atol=1e-8, limits=True, pose_prior=None, backtrack=False):
    """Minimise the energy over generalised coordinates and shared parameters.

    Parameters
    ----------
    energy : Energy
    q0 : ndarray (K, N_DOFS)
    shared0 : ndarray
    max_iter : int
    shared_lower, shared_upper : ndarray, optional
        Bounds of the shared parameters.
    limits : bool
        Keep the joints within their limits (bounds); False leaves them free.
    pose_prior : PosePrior, optional
        The prior on the key poses (:func:`.pose_prior.pose_prior`); default none.
    backtrack : bool
        Halve a rejected step once before raising the damping
        (:func:`~.lm.least_squares`).

    Returns
    -------
    q : ndarray (K, N_DOFS)
    shared : ndarray
    X : ndarray (K, 18, 3)
        The model's points at ``q``.
    result : LMResult
    """
    K = energy.K
    ns = energy.layout.n
    nq = K * N_DOFS
    q_anchor = np.clip(q0, DOF_LOWER, DOF_UPPER) if limits else np.array(q0, float)
    fun = _objective(energy, q_anchor, pose_prior)
    qlo = DOF_LOWER if limits else np.full(N_DOFS, -np.inf)
    qup = DOF_UPPER if limits else np.full(N_DOFS, np.inf)
    lo = np.concatenate([np.tile(qlo, K), np.full(ns, -np.inf) if shared_lower is None else shared_lower])
    up = np.concatenate([np.tile(qup, K), np.full(ns, np.inf) if shared_upper is None else shared_upper])
    x0 = np.concatenate([q_anchor.ravel(), shared0])
    res = least_squares(fun, x0, lo, up, max_iter=max_iter, ftol=ftol, atol=atol, backtrack=backtrack)
    q = res.x[:nq].reshape(K, N_DOFS)
    s = res.x[nq:]
    X = fk_points(q, np.exp(s[energy.layout.lengths])[BONE_GROUP])
    return q, s, X, res


def held_focal_bounds(energy, shared):
    """Bounds (lower, upper) of the shared parameters that hold the focal length at ``shared``'s."""
    i = energy.layout.cam.start + energy.cam.focal_slot
    lo = np.full(energy.layout.n, -np.inf)
    up = np.full(energy.layout.n, np.inf)
    lo[i] = up[i] = shared[i]
    return lo, up


def refine_focal(energy, q, shared, pose_prior=None, inner_iter=40, max_rounds=12, tol=1e-6,
                 backtrack=False):
    """Newton's method on the profile of the energy in the log focal length.

    Step 2's Levenberg–Marquardt barely moves an unknown focal length: at
    4-5 m with the body 0.5 m deep the view is nearly orthographic, so the
    focal length and every keyframe's depth trade off almost exactly (``f / Z``
    fixes the image size) and the Schur complement of ``log f`` in ``J^T J`` is
    about 1e-6 of its diagonal, against which Marquardt's damping (relative to
    the diagonal) suppresses any step.  Here the focal length is held while
    the rest is solved (each solve warm-started), and moved by the Newton step
    of that profile: the Gauss–Newton step's focal component ``-(A^-1 g)_f``
    (at a minimum of the rest it is ``-g_f / schur``, the envelope theorem).
    Each move carries every keyframe's root depth along the camera ray in
    proportion (the image barely changes: the predictor of the solve), and
    is halved until the profile's cost falls.

    Parameters
    ----------
    energy : Energy
        With a free focal length.
    q : ndarray (K, N_DOFS)
    shared : ndarray
        Step 2's solution.
    pose_prior : PosePrior, optional
    inner_iter : int
        Levenberg–Marquardt steps of each solve at a held focal length.
    max_rounds : int
        Newton steps at most.
    tol : float
        Stop when the step in log f is below this.

    Returns
    -------
    q, shared, X, result
        As :func:`fit_skeleton`; ``result.iterations`` counts every solve's steps.
    rounds : int
        Newton steps taken.
    """
    cam, L = energy.cam, energy.layout
    if not cam.free_focal:
        raise ValueError("refine_focal: the energy's focal length is known")
    K = energy.K
    nq = K * N_DOFS
    i = L.cam.start + cam.focal_slot
    iterations = 0

    def held(q0, s0):
        nonlocal iterations
        lo, up = held_focal_bounds(energy, s0)
        out = fit_skeleton(energy, q0, s0, max_iter=inner_iter, shared_lower=lo, shared_upper=up,
                           pose_prior=pose_prior, backtrack=backtrack, ftol=1e-10, atol=1e-16)
        iterations += out[3].iterations
        return out

    def moved(q0, s0, step):
        # keep each root's image, carry its camera depth with the focal length
        R, t, *_ = cam.evaluate(s0[L.cam])
        pc = np.einsum("kab,kb->ka", R, q0[:, :3]) + t
        pc[:, 2] *= np.exp(step)
        q1 = np.array(q0, float)
        q1[:, :3] = np.einsum("kba,kb->ka", R, pc - t)
        s1 = np.array(s0, float)
        s1[i] += step
        return q1, s1

    cur = held(q, shared)
    rounds = 0
    for _ in range(max_rounds):
        qc, sc, _, res = cur
        x = res.x
        fun = _objective(energy, np.clip(qc, DOF_LOWER, DOF_UPPER), pose_prior)
        _, g, A = fun(x, True)
        Ad = A.dense() if isinstance(A, BlockArrow) else A
        e = np.zeros(x.size)
        e[nq + i] = 1.0
        try:
            v = np.linalg.solve(Ad + np.eye(x.size) * 1e-12 * np.abs(np.diag(Ad)).max(), e)
        except np.linalg.LinAlgError:
            break
        step = float(np.clip(-(v @ g), -0.3, 0.3))   # -(A^-1 g)_f, A symmetric
        if abs(step) < tol:
            break
        rounds += 1
        for _ in range(4):
            trial = held(*moved(qc, sc, step))
            if trial[3].cost < res.cost:
                cur = trial
                break
            step *= 0.5
        else:
            break
    q, s, X, res = cur
    res.iterations = iterations
    return q, s, X, res, rounds
