"""Soft key poses (``Settings.key_poses = "soft"``): the key poses are priors of one program.

The scene is the procedural jump of ``test_interpolation`` (15 fps, static camera, 1 px
tracking noise, true key poses); a key pose is spoiled on purpose to see the prior give
way to the images and physics.
"""


import numpy as np
import pytest

from solvers.log import Log

from test_interpolation import G, make_scene, solve  # noqa: E402  (tests/solvers is on sys.path)


pytestmark = pytest.mark.usefixtures("private_function_cache")


def _depth_direction(capture, kr, frame, root):
    R, t = kr.camera.pose(frame) if kr.camera.pose(frame) is not None else capture.camera.pose(frame)
    ray = np.asarray(root) + np.asarray(R).T @ np.asarray(t)     # root minus the camera centre
    return ray / np.linalg.norm(ray)


def _displace_key(kr, frame, delta):
    """A copy of the keyframe result with the root of the key pose at ``frame`` moved."""
    import copy
    kr = copy.deepcopy(kr)
    a = kr.actors[0]
    i = list(a.frames).index(frame)
    cols = [a.dof_names.index(d) for d in ("root.tx", "root.ty", "root.tz")]
    a.dof_values[i, cols] += delta
    return kr


def test_settings_name_a_bad_key_pose_mode():
    from solvers.interpolation.problem import Settings
    with pytest.raises(ValueError, match="settings.key_poses"):
        Settings(key_poses="loose").validate()
    with pytest.raises(ValueError, match="settings.key_depth_sigma_m"):
        Settings(key_depth_sigma_m=0.0).validate()
    with pytest.raises(ValueError, match="settings.force_rate_weight"):
        Settings(force_rate_weight=-1.0).validate()


def test_soft_keys_make_one_program_with_a_ray_shaped_prior():
    from solvers.interpolation import problem as pr
    _, capture, truth, kr = make_scene(keyframes=4)
    prob = pr.build_problem(capture, kr, "athlete", pr.Settings(key_poses="soft"))
    assert prob.n_segments == 1
    seg = prob.segment(0)
    assert seg.soft_keys and [t for t, _, _ in seg.key_prior] == [int(k) - 1 for k in prob.key_frames]
    t, qk, W = seg.key_prior[1]
    d = _depth_direction(capture, kr, int(prob.key_frames[1]), qk[:3])
    s = prob.settings
    # along the ray: the depth width; across it: about a pixel at the root's depth
    assert d @ W[:3, :3] @ d == pytest.approx(1.0 / s.key_depth_sigma_m ** 2, rel=1e-9)
    e = np.cross(d, [0.0, 0.0, 1.0])
    e /= np.linalg.norm(e)
    lateral = 1.0 / np.sqrt(e @ W[:3, :3] @ e)
    assert 1e-3 < lateral < 0.02 < s.key_depth_sigma_m
    assert W[6, 6] == pytest.approx(1.0 / s.key_angle_sigma_rad ** 2)
    hard = pr.build_problem(capture, kr, "athlete", pr.Settings(key_poses="hard"))
    assert hard.n_segments == 3 and not hard.segment(0).key_prior


def test_soft_program_derivatives_match_finite_differences():
    """The key prior, the force-rate term and the end frames' contact rows, differentiated."""
    from solvers.interpolation import problem as pr
    from solvers.interpolation.layout import Layout, initial_guess
    from solvers.interpolation.oracle import Oracle
    from solvers.interpolation.transcription import initial_forces
    _, capture, truth, kr = make_scene(keyframes=4)
    prob = pr.build_problem(capture, kr, "athlete", pr.Settings(key_poses="soft", force_rate_weight=5.0))
    seg = prob.segment(0)
    lay = Layout(seg, prob.dt, prob.settings)
    orc = Oracle(prob, seg, lay)
    assert orc.key_A is not None and orc.rate_A is not None
    assert 0 in set(orc.cr_t) and seg.n - 1 in set(orc.cr_t)    # the end frames' contacts hold
    x = initial_guess(prob, seg, lay)
    orc.x_target0 = x[lay.n_ctrl + lay.n_force:].copy()
    initial_forces(orc, x)
    x = x + np.random.default_rng(0).normal(size=x.size) * 1e-3
    _, grad = orc.grad_f(x)
    _, jd = orc.jac_g(x)
    J = orc.J_sp.copy()
    J.data = jd
    J = J.toarray()
    rng = np.random.default_rng(2)
    end_ctrls = np.concatenate([idx[[0, -1]].ravel() for *_, idx in lay.groups])
    cols = np.concatenate([end_ctrls[rng.choice(len(end_ctrls), 10, replace=False)],
                           rng.choice(lay.n_ctrl, 8, replace=False),
                           lay.n_ctrl + rng.choice(lay.n_force, 8, replace=False),
                           np.arange(lay.n_ctrl + lay.n_force, lay.nx)[:6]])
    eps = 1e-6
    for i in cols:
        e = np.zeros_like(x)
        e[i] = eps
        fd = (orc.f(x + e) - orc.f(x - e)) / (2 * eps)
        assert fd == pytest.approx(grad[i], rel=1e-5, abs=1e-4)
        dg = (orc.g(x + e) - orc.g(x - e)) / (2 * eps)
        assert np.allclose(dg, J[:, i], atol=1e-5)
    # the quadratic terms' Hessian is exact: a Gauss-Newton Hessian holds it
    H = orc.H_const.toarray()
    A = orc.key_A.toarray()
    quad = 2.0 * A.T @ orc.key_W.toarray() @ A
    assert np.all(np.abs(quad[np.abs(H) == 0]) < 1e-12)


def test_key_pose_displaced_in_depth_is_pulled_back_and_velocity_is_continuous():
    """The interior key pose's root is moved 5 cm along the camera ray (what a monocular
    keyframe stage gets wrong): the soft program puts it back near the motion the tracks
    and physics imply; held hard, the motion kinks into it."""
    _, capture, truth, kr = make_scene(keyframes=4)
    k = int(capture.actors[0].keyframes[1])
    root = truth.q[k - 1, :3]
    d = _depth_direction(capture, kr, k, root)
    bad = _displace_key(kr, k, 0.05 * d)
    soft, _ = solve(capture, bad, key_poses="soft")
    hard, _ = solve(capture, bad, key_poses="hard")
    a, h = soft.actors[0], hard.actors[0]
    assert a.converged, a.diagnostics["message"]
    i = k - int(a.frames[0])
    err_soft = np.linalg.norm(a.dof_values[i, :3] - root)
    err_hard = np.linalg.norm(h.dof_values[i, :3] - root)
    assert err_hard == pytest.approx(0.05, abs=1e-6)              # held where it was put
    assert err_soft < 0.5 * err_hard
    d_soft = a.diagnostics
    assert d_soft["velocity_jump_at_keyframes_max"] == 0.0 and len(d_soft["segments"]) == 1
    # velocity continuous: the root's central second difference at the keyframe stays
    # near the recording's there (0.50 g); with the hard key it spikes.  Measured: soft
    # 0.74 g, hard 1.32 g (at the flier's acceleration weight 3000: 0.73 and 1.53)
    fps = capture.video.fps

    def kink(q):
        acc = np.diff(np.asarray(q)[:, :3], 2, axis=0) * fps ** 2      # acc[j] is at frame j + 1
        return np.linalg.norm(acc[i - 1]) / G

    recorded = kink(truth.q)
    assert abs(kink(a.dof_values) - recorded) < 0.5 * abs(kink(h.dof_values) - recorded)
    mg = a.mass_kg * G
    assert d_soft["root_residual_force_N_max"] < 0.005 * mg
    assert d_soft["contact_slide_mm_mean"] < 1.0
    assert d_soft["ground_penetration_mm_max"] < 1.0


def test_the_prior_widths_say_how_far_true_key_poses_may_move():
    """The procedural jump is kinematic (physics pulls the solution off its "truth"): with the
    default widths the key poses give way by several cm; narrow widths keep them closer."""
    _, capture, truth, kr = make_scene(keyframes=4)
    keys = capture.actors[0].keyframes

    def drift(**widths):
        result, _ = solve(capture, kr, key_poses="soft", **widths)
        a = result.actors[0]
        assert a.converged, a.diagnostics["message"]
        i = np.array(keys) - int(a.frames[0])
        return np.linalg.norm(a.dof_values[i, :3] - truth.q[np.array(keys) - 1, :3], axis=1).max()

    loose = drift()
    tight = drift(key_depth_sigma_m=0.003, key_lateral_px=0.3, key_angle_sigma_rad=0.003)
    assert tight < 0.5 * loose


def test_failed_soft_program_falls_back_to_held_keys_or_fails():
    """A soft program that stops early is solved again with the key poses held: a success
    only if those segments converge, and the result says so."""
    from solvers.interpolation import problem as pr
    from solvers.interpolation.solve import solve_segments
    _, capture, truth, kr = make_scene(keyframes=4)
    prob = pr.build_problem(capture, kr, "athlete", pr.Settings(key_poses="soft", max_iter=3))
    log = Log()
    sols = solve_segments(prob, log)
    assert [s.status for s in sols] == ["not_converged"]          # the pieces failed as well
    result, log = solve(capture, kr, key_poses="soft", max_iter=3)
    assert result.actors[0].status == "not_converged"
    # a soft program that cannot converge, with pieces that can
    prob = pr.build_problem(capture, kr, "athlete", pr.Settings(key_poses="soft"))
    from solvers.interpolation import solve as solve_mod
    failed = solve_mod.solve_segment(prob, prob.segment(0), ipopt_options={"max_iter": 2})
    assert failed.status == "not_converged"
    log = Log()
    out = solve_mod._hard_if_soft_failed(prob, [failed], True, None, 1, log)
    assert [s.status for s in out] == ["converged"] * 3
    assert all("hard_after_soft" in s.stats for s in out)
    assert any("key poses held" in t for lv, t in log.messages if lv == "WARNING")


def test_soft_program_starts_from_a_given_motion():
    """``solve_segments(q_init=...)`` (the starting motion of ``init.py``) with soft key poses:
    one motion over all frames, the end controls fitted too."""
    from solvers.interpolation import problem as pr
    from solvers.interpolation.solve import solve_segments
    _, capture, truth, kr = make_scene(keyframes=4)
    prob = pr.build_problem(capture, kr, "athlete", pr.Settings(key_poses="soft"))
    q0 = truth.q[prob.frames - 1] + 0.01
    sols = solve_segments(prob, Log(), q_init=q0)
    assert [s.status for s in sols] == ["converged"]
    assert list(sols[0].frames) == list(prob.frames)
    with pytest.raises(ValueError, match="q_init"):
        solve_segments(prob, Log(), q_init=q0[:-1])
