"""Step 2's numerical pieces: the block normal equations and their solve, the batched
inverse kinematics and forward-kinematics Jacobian, each against its plain reference."""

import numpy as np
import pytest

from solvers import names, scenes
from solvers.formats import parse_capture
from solvers.keyframes import density
from solvers.keyframes.camera import CameraModel
from solvers.keyframes.energy import Energy, Weights
from solvers.keyframes.fit import _mapped, fk_points, fk_with_jacobian, fit_skeleton, initial_q
from solvers.keyframes.lm import BlockArrow, _bounded_step, least_squares
from solvers.keyframes.problem import BONE_GROUP, build_problem
from solvers.keyframes.signs import build_points
from solvers.skeleton import N_DOFS, default_bone_lengths, forward_kinematics
from solvers.skeleton.ik import _inverse_kinematics_reference, inverse_kinematics

P = names.POINT_INDEX


def _random_block_system(rng, K=6, m=7, ns=4, coupled=True, links=None):
    """A J^T J with the keyframe structure: per-block rows, neighbour rows, shared rows.

    ``links``: the unknowns of each block the neighbour rows touch (all by default).
    """
    links = np.arange(m) if links is None else np.asarray(links)
    n = K * m + ns
    rows = []
    for k in range(K):
        J = np.zeros((3 * m, n))
        J[:, k * m:(k + 1) * m] = rng.normal(size=(3 * m, m))
        J[:, K * m:] = rng.normal(size=(3 * m, ns))
        rows.append(J)
    if coupled:
        for k in range(K - 1):
            J = np.zeros((3, n))
            J[:, k * m + links] = rng.normal(size=(3, len(links)))
            J[:, (k + 1) * m + links] = rng.normal(size=(3, len(links)))
            J[:, K * m:] = rng.normal(size=(3, ns))
            rows.append(J)
    J = np.vstack(rows)
    A = J.T @ J
    D = np.stack([A[k * m:(k + 1) * m, k * m:(k + 1) * m] for k in range(K)])
    E = np.stack([A[(k + 1) * m:(k + 2) * m, k * m:(k + 1) * m] for k in range(K - 1)]) if coupled else None
    C = np.stack([A[k * m:(k + 1) * m, K * m:] for k in range(K)])
    return A, BlockArrow(D, E, C, A[K * m:, K * m:].copy())


@pytest.mark.parametrize("coupled,links", [(True, None), (True, [5, 1, 3]), (False, None)])
def test_block_solve_equals_the_dense_solve(coupled, links):
    """Dense Cholesky against the banded one (with the coupled unknowns reordered last)."""
    rng = np.random.default_rng(0)
    A, blocks = _random_block_system(rng, coupled=coupled, links=links)
    n = A.shape[0]
    assert np.array_equal(blocks.dense(), A)
    x = rng.normal(size=n)
    assert np.allclose(blocks.matvec(x), A @ x, rtol=1e-12, atol=1e-12 * np.abs(A).max())
    assert np.array_equal(blocks.diagonal(), np.diag(A))
    damping = 1e-3 * np.diag(A)
    rhs = rng.normal(size=n)
    for fixed in (None, rng.random(n) < 0.2):
        M = A + np.diag(damping)
        if fixed is not None:
            M[fixed, :] = 0.0
            M[:, fixed] = 0.0
            M[fixed, fixed] = 1.0
        expected = np.linalg.solve(M, rhs)
        got = blocks.solve(damping, rhs, fixed)
        assert np.allclose(got, expected, rtol=1e-9, atol=1e-10 * np.abs(expected).max())


def test_bounded_step_is_the_same_with_blocks_and_dense():
    """The active set (held and clipped unknowns) gives the same step both ways."""
    rng = np.random.default_rng(1)
    A, blocks = _random_block_system(rng)
    n = A.shape[0]
    lower, upper = np.full(n, -0.05), np.full(n, 0.05)
    x = rng.uniform(-0.05, 0.05, n)
    x[:5] = 0.05                                     # at the upper bound
    g = 10.0 * rng.normal(size=n)
    damping = 1e-3 * np.diag(A)
    dense = _bounded_step(A, g, damping, x, lower, upper)
    block = _bounded_step(blocks, g, damping, x, lower, upper)
    assert np.any(np.isclose(np.abs(x + dense), 0.05))   # some bound did bind
    assert np.allclose(block, dense, atol=1e-12)
    assert np.all(x + block >= lower - 1e-15) and np.all(x + block <= upper + 1e-15)


@pytest.fixture(scope="module")
def problem():
    """Eight noisy keyframes of a procedural jump with stationary ground contacts."""
    m = scenes.procedural_jump(fps=30.0)
    cam = scenes.static_camera(m, 1280, 720)
    doc, _ = scenes.make_capture(m, cam, keyframes=8, noise_px=1.0, seed=0, extrinsics="static",
                                 known_focal=True)
    return build_problem(parse_capture(doc))


def _random_system(problem, seed):
    """The fixture's energy at random poses: (energy, X, dX/dq, dX/dshared (random), shared)."""
    cm = CameraModel(problem.K, problem.R, problem.t, problem.focal, problem.principal)
    e = Energy(problem, cm, Weights(), 0.3, 0.0)
    rng = np.random.default_rng(seed)
    L = default_bone_lengths()
    q = rng.normal(0.0, 0.2, (problem.K, N_DOFS))
    X, J = fk_with_jacobian(q, L)
    dXds = rng.normal(size=(problem.K, 54, e.layout.n))
    s = np.concatenate([np.log(L[[list(BONE_GROUP).index(g) for g in range(10)]]), [0.07, 0.025, 0.0]])
    return e, X, J[:, :, :N_DOFS], dXds, s


def test_normal_blocks_are_the_normal_equations(problem):
    e, X, dXdq, dXds, s = _random_system(problem, 2)
    assert len(e.sta) and e.block_tridiagonal
    c1, g1, blocks = e.normal_blocks(X, dXdq, dXds, s)
    c2, g2, A = e.normal_equations(X, dXdq, dXds, s)
    assert isinstance(blocks, BlockArrow) and blocks.E is not None
    assert c1 == c2 and np.array_equal(g1, g2)
    assert np.allclose(blocks.dense(), A, rtol=0, atol=1e-9 * np.abs(A).max())
    # the stationary contacts do couple neighbours
    assert np.abs(blocks.E).max() > 0


def test_stationary_rows_by_keyframe_products_equal_the_pairwise_sums(problem):
    """The stationary contacts' share of the blocks, by weighted products per keyframe
    (``Energy._stationary_blocks``), equals the pair-by-pair sums it replaced; and the
    rows' Jacobian gathered by kind of row equals the dense (K, M, 54) one multiplied out."""
    e, X, dXdq, dXds, s = _random_system(problem, 3)
    assert e._sta_blocks is not None
    c1, g1, fast = e.normal_blocks(X, dXdq, dXds, s)
    e._sta_blocks = None
    c2, g2, pairwise = e.normal_blocks(X, dXdq, dXds, s)
    scale = np.abs(pairwise.dense()).max()
    assert c1 == pytest.approx(c2, rel=1e-12)
    assert np.allclose(g1, g2, rtol=0, atol=1e-10 * np.abs(g2).max())
    assert np.allclose(fast.dense(), pairwise.dense(), rtol=0, atol=1e-10 * scale)
    # the frame rows: gathered by kind (normal_blocks) = dense JX products (frame_terms)
    r, JX, JS = e.frame_terms(X, s)
    Jq = JX @ dXdq
    Js = JS + JX @ dXds
    D_dense = Jq.transpose(0, 2, 1) @ Jq
    C_dense = Jq.transpose(0, 2, 1) @ Js
    sta, e.sta = e.sta, e.sta[:0]          # the frames' rows alone
    _, _, frames_only = e.normal_blocks(X, dXdq, dXds, s)
    e.sta = sta
    assert np.allclose(frames_only.D, D_dense, rtol=0, atol=1e-10 * np.abs(D_dense).max())
    assert np.allclose(frames_only.C, C_dense, rtol=0, atol=1e-10 * np.abs(C_dense).max())


def test_step2_with_block_and_dense_systems_agrees(problem, monkeypatch):
    """The same Levenberg-Marquardt iterations whether the matrix is blocks or dense."""
    cm = CameraModel(problem.K, problem.R, problem.t, problem.focal, problem.principal)
    e = Energy(problem, cm, Weights(), 0.3, 0.0)
    L = default_bone_lengths()
    rays = np.concatenate([problem.uv - problem.principal, problem.focal[:, None, None] * np.ones((problem.K, 18, 1))],
                          axis=-1) / problem.focal[:, None, None]
    Xc = build_points(np.nan_to_num(rays), problem.observed, np.full(problem.K, 4.5), L, problem.hints,
                      np.ones((problem.K, 17), np.int8), 0.02, honour_hints=True)[0]
    Xw = np.einsum("kba,kjb->kja", problem.R, Xc - problem.t[:, None, :])
    q0 = initial_q(Xw)
    s0 = np.concatenate([np.log(L[[list(BONE_GROUP).index(g) for g in range(10)]]), [0.07, 0.025, 0.0]])
    out_blocks = fit_skeleton(e, q0, s0, max_iter=6)
    blocks_ne = Energy.normal_blocks

    def dense_ne(self, *args):
        c, g, A = blocks_ne(self, *args)
        return c, g, A.dense()

    monkeypatch.setattr(Energy, "normal_blocks", dense_ne)
    out_dense = fit_skeleton(e, q0, s0, max_iter=6)
    assert out_blocks[3].cost < 0.5 * e.cost(fk_points(q0, np.exp(s0[:10])[BONE_GROUP]), s0)
    assert out_blocks[3].cost == pytest.approx(out_dense[3].cost, rel=1e-7)
    assert np.allclose(out_blocks[0], out_dense[0], atol=1e-6)
    assert np.allclose(out_blocks[3].A, out_dense[3].A, rtol=0, atol=1e-8 * np.abs(out_dense[3].A).max())


def test_backtracking_lm_solves_a_bounded_rosenbrock():
    """Halving rejected steps keeps the solver correct (box, curved valley)."""
    def fun(x, normal):
        r = np.array([10.0 * (x[1] - x[0] ** 2), 1.0 - x[0]])
        if not normal:
            return 0.5 * float(r @ r)
        J = np.array([[-20.0 * x[0], 10.0], [-1.0, 0.0]])
        return 0.5 * float(r @ r), J.T @ r, J.T @ J

    for backtrack in (False, True):
        res = least_squares(fun, [-1.2, 1.0], lower=[-2.0, -2.0], upper=[2.0, 2.0], max_iter=200,
                            ftol=1e-15, atol=1e-20, backtrack=backtrack)
        assert np.allclose(res.x, [1.0, 1.0], atol=1e-6), backtrack
        res = least_squares(fun, [-1.2, 1.0], lower=[-2.0, -2.0], upper=[0.5, 2.0], max_iter=200,
                            ftol=1e-15, atol=1e-20, backtrack=backtrack)
        assert res.x[0] == pytest.approx(0.5) and res.x[1] == pytest.approx(0.25, abs=1e-6)


def test_batched_inverse_kinematics_equals_the_per_joint_reference():
    rng = np.random.default_rng(3)
    L = default_bone_lengths()
    q = rng.uniform(-2.0, 2.0, (300, N_DOFS))
    X = forward_kinematics(q, L) + rng.normal(scale=0.03, size=(300, 18, 3))
    X[:3, P["knee.L"]] = X[:3, P["hip.L"]] + 0.5 * (X[:3, P["ankle.L"]] - X[:3, P["hip.L"]])  # straight leg
    X[3] = X[3, :1]                                  # all points at one place: degenerate frames
    for clip in (False, True):
        assert np.abs(inverse_kinematics(X, clip_to_limits=clip)
                      - _inverse_kinematics_reference(X, clip_to_limits=clip)).max() < 1e-12
    assert np.abs(inverse_kinematics(X[7]) - _inverse_kinematics_reference(X[7])).max() < 1e-12
    X4 = X[:300].reshape(3, 100, 18, 3)
    assert np.abs(inverse_kinematics(X4) - _inverse_kinematics_reference(X4)).max() < 1e-12


def test_forward_kinematics_jacobian_buffers_equal_casadi_results():
    rng = np.random.default_rng(4)
    for K in (1, 5):
        q = rng.normal(0.0, 0.5, (K, N_DOFS))
        L = default_bone_lengths(1.6)
        X, J = fk_with_jacobian(q, L)
        P_, J_ = _mapped(K)[0](q.T, np.repeat(L[:, None], K, 1))
        assert np.array_equal(X, P_.full().T.reshape(K, 18, 3))
        assert np.array_equal(J, J_.full().reshape(54, K, N_DOFS + 17).transpose(1, 0, 2))


def test_forward_kinematics_point_buffers_equal_casadi_results():
    rng = np.random.default_rng(5)
    for K in (1, 5):
        q = rng.normal(0.0, 0.5, (K, N_DOFS))
        L = default_bone_lengths(1.6)
        X_ = _mapped(K)[1](q.T, np.repeat(L[:, None], K, 1)).full().T.reshape(K, 18, 3)
        X = fk_points(q, L)
        assert np.array_equal(X, X_)
        assert X.strides == X_.strides          # einsum's sums follow the layout


def test_density_table_equals_the_spline_bit_for_bit():
    grid = density._A_GRID
    rng = np.random.default_rng(6)
    a = np.concatenate([rng.uniform(-30.0, 30.0, 20000), rng.normal(0.0, 3.0, 5000).clip(-30, 30), grid,
                        np.nextafter(grid, 100.0).clip(-30, 30), np.nextafter(grid, -100.0).clip(-30, 30), [np.nan]])
    assert np.array_equal(density._phi_table(a), density._PHI(a), equal_nan=True)
    assert np.array_equal(density._phi_table(a.reshape(4, -1).T), density._PHI(a.reshape(4, -1).T), equal_nan=True)
    assert float(density._phi_table(np.float64(0.3))) == float(density._PHI(0.3))


def test_camera_evaluation_is_reused_only_for_the_same_parameters():
    cm = CameraModel(3, None, None, None, np.array([640.0, 360.0]))
    a = cm.evaluate(np.array([np.log(1000.0), 0.1, 0.02, 1.5]))
    b = cm.evaluate(np.array([np.log(1000.0), 0.1, 0.02, 1.5]))
    c = cm.evaluate(np.array([np.log(1000.0), 0.1, 0.03, 1.5]))
    assert all(x is y for x, y in zip(a, b))
    assert not np.array_equal(a[0], c[0]) and not np.array_equal(a[3], c[3])
    assert not any(x.flags.writeable for x in c)
