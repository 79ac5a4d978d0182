"""The image term's residual curvature in the segment programs' Hessian.

A Gauss-Newton Hessian of the image term leaves out the residuals times the
projections' second derivatives; ``Oracle._image_curvature`` adds the positive
part of it, and ``transcription._CurvatureSwitch`` turns it on once the
objective starts to rise (docs/design/interpolation.md, ``oracle.py``).
Nothing here is timed.
"""

import numpy as np
import pytest

from solvers.formats import parse_capture

pytestmark = pytest.mark.usefixtures("private_function_cache")


def _scene(keyframes=5, fps=15.0):
    from solvers.interpolation.reference import keyframe_result_from_truth
    from solvers.scenes.cameras import static_camera
    from solvers.scenes.capture_builder import make_capture
    from solvers.scenes.motions import procedural_jump
    m = procedural_jump(fps=fps)
    doc, truth = make_capture(m, static_camera(m), keyframes=keyframes, noise_px=0.0,
                              track_noise_px=1.0, seed=0)
    capture = parse_capture(doc)
    return capture, keyframe_result_from_truth(capture, truth)


@pytest.fixture(scope="module")
def segment():
    from solvers.interpolation import problem as pr
    from solvers.interpolation.layout import Layout, initial_guess
    from solvers.interpolation.oracle import Oracle
    from solvers.interpolation.transcription import initial_forces
    capture, kr = _scene()
    prob = pr.build_problem(capture, kr, "athlete")
    seg = prob.segment(1)
    lay = Layout(seg, prob.dt, prob.settings)
    orc = Oracle(prob, seg, lay)
    x = initial_guess(prob, seg, lay)
    orc.x_target0 = x[lay.n_ctrl + lay.n_force:].copy()
    initial_forces(orc, x)
    # away from the images, so the residuals (and their curvature) are not small
    x[:lay.n_ctrl] += np.random.default_rng(0).normal(size=lay.n_ctrl) * 0.05
    return prob, seg, lay, orc, x


def _dense(orc, data):
    import scipy.sparse as sp
    H = sp.csc_matrix((data, orc.H_sp.indices, orc.H_sp.indptr), shape=orc.H_sp.shape).toarray()
    return H + np.triu(H, 1).T


def test_image_gradient_with_respect_to_the_points_matches_finite_differences(segment):
    prob, seg, lay, orc, x = segment
    c = dict(orc.evaluate(x, True))
    grad = orc._image_point_gradient(c)                        # (n, 18, 3)

    def image_objective(P):
        Xc = np.einsum("tab,tjb->tja", seg.cam_R, P) + seg.cam_t[:, None]
        proj = seg.cam_f[:, None, None] * Xc[..., :2] / Xc[..., 2:3] + seg.cam_c[:, None]
        d = {"proj": proj}
        orc._image_terms(d)
        return d["img_f"]

    P = c["P"].copy()
    assert image_objective(P) == pytest.approx(c["img_f"], rel=1e-10)
    rng = np.random.default_rng(2)
    eps = 1e-6
    for _ in range(12):
        t, j, a = rng.integers(seg.n), rng.integers(18), rng.integers(3)
        if not np.any(orc.wobs[t, :, j]):
            continue
        e = np.zeros_like(P)
        e[t, j, a] = eps
        fd = (image_objective(P + e) - image_objective(P - e)) / (2 * eps)
        assert fd == pytest.approx(grad[t, j, a], rel=1e-5, abs=1e-6)


def test_residual_curvature_is_the_positive_part_of_the_points_second_derivatives(segment):
    prob, seg, lay, orc, x = segment
    c = orc.evaluate(x, True)
    Hs = orc._image_curvature(c, 1.0)                          # (n, 37, 37)
    assert Hs is not None and Hs.shape == (seg.n, 37, 37)
    # the matrix it projects: second derivatives of lam . P(q), lam the image gradient
    from solvers.skeleton import forward_kinematics
    lam = orc._image_point_gradient(c)
    t = seg.n // 2
    q = c["Q"][0][t]

    def weighted(qv):
        return float(np.sum(lam[t] * forward_kinematics(qv[None], prob.lengths)[0]))

    eps = 1e-4
    S = np.zeros((37, 37))
    for i in range(37):
        for k in range(i, 37):
            ei, ek = np.eye(37)[i] * eps, np.eye(37)[k] * eps
            S[i, k] = S[k, i] = (weighted(q + ei + ek) - weighted(q + ei - ek)
                                 - weighted(q - ei + ek) + weighted(q - ei - ek)) / (4 * eps * eps)
    w, V = np.linalg.eigh(S)
    expected = (V * np.maximum(w, 0.0)) @ V.T
    assert np.any(w < -1e-3 * np.abs(w).max())                 # there is a negative part to drop
    assert np.allclose(Hs[t], expected, atol=1e-4 * np.abs(S).max())


def test_curvature_is_positive_semidefinite_per_frame_and_reaches_the_hessian(segment):
    prob, seg, lay, orc, x = segment
    c = orc.evaluate(x, True)
    Hs = orc._image_curvature(c, 1.0)
    ev = np.linalg.eigvalsh(Hs)
    assert ev.min() >= -1e-9 * ev.max()
    lam_g = np.zeros(orc.ng)
    orc.image_curvature = False
    H0 = _dense(orc, orc.hess(x, 1.0, lam_g))
    orc.image_curvature = True
    try:
        H1 = _dense(orc, orc.hess(x, 1.0, lam_g))
    finally:
        orc.image_curvature = False
    D = H1 - H0
    assert np.abs(D).max() > 1e-6 * np.abs(H0).max()          # it does something
    assert np.abs(D[lay.n_ctrl:]).max() == 0.0                 # on the controls only
    assert np.all(np.diag(D)[:lay.n_ctrl] >= -1e-9 * np.abs(D).max())


def test_switch_turns_the_curvature_on_when_the_objective_rises_near_feasibility():
    from solvers.interpolation.transcription import _CurvatureSwitch

    class Orc:
        image_curvature = False

    lbg, ubg = np.zeros(3), np.array([0.0, 0.0, np.inf])
    orc = Orc()
    sw = _CurvatureSwitch(orc, lbg, ubg, 1e-3)
    sw(100.0, np.array([0.5, 0.0, 1.0]))
    sw(90.0, np.array([0.1, 0.0, 1.0]))
    sw(95.0, np.array([0.1, 0.0, 1.0]))       # rises, constraints far from met: keep going
    assert not orc.image_curvature
    sw(80.0, np.array([0.0, 1e-3, 5.0]))
    sw(79.0, np.array([0.0, -2e-3, 5.0]))
    assert not orc.image_curvature            # falls: Gauss-Newton is doing fine
    sw(79.5, np.array([0.0, -2e-3, 7.0]))     # rises with the constraints within 10 x tol
    assert orc.image_curvature and sw.since == 5


def test_segment_that_never_rises_is_solved_as_with_gauss_newton_alone():
    from solvers.interpolation import problem as pr
    from solvers.interpolation.transcription import solve_segment
    capture, kr = _scene()
    prob = pr.build_problem(capture, kr, "athlete")
    seg = prob.segment(0)
    plain = solve_segment(prob, seg, ipopt_options={"image_curvature": False})
    auto = solve_segment(prob, seg)
    assert plain.status == auto.status == "converged"
    assert plain.stats["image_curvature_from"] is None
    if auto.stats["image_curvature_from"] is None:
        assert auto.iterations == plain.iterations
        assert np.array_equal(auto.x, plain.x)
    else:                                     # switched on: the same optimum, no more iterations
        assert auto.iterations <= plain.iterations
        assert auto.stats["objective"] == pytest.approx(plain.stats["objective"], rel=1e-3)


def test_bad_curvature_option_is_refused():
    from solvers.interpolation import problem as pr
    from solvers.interpolation.transcription import solve_segment
    capture, kr = _scene(keyframes=4)
    prob = pr.build_problem(capture, kr, "athlete")
    with pytest.raises(ValueError, match="image_curvature"):
        solve_segment(prob, prob.segment(0), ipopt_options={"image_curvature": "sometimes"})
