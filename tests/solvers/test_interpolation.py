"""Physics-based motion interpolation (paper §5.2): model, program, hard cases, the stage.

The scenes come from ``solvers.scenes`` (a procedural countermovement jump at
15 fps and a short walk), seen by a static camera with 1 px tracking noise;
the key poses are the true ones, so the interpolation is tested on its own.
No test is timed (speed figures: ``benchmarks/interpolation.py``).
"""

import copy
import io
import threading

import numpy as np
import pytest

from solvers import cli, dynamics, names
from solvers.formats import load_result, parse_capture, save_result
from solvers.log import Cancelled, Log
from solvers.skeleton import ACTUATED_DOF_NAMES, DOF_NAMES, forward_kinematics, segment_orientations

P = names.POINT_INDEX
G = 9.81


pytestmark = pytest.mark.usefixtures("private_function_cache")


def make_scene(motion="jump", keyframes=4, fps=15.0, noise=1.0, seed=0):
    from solvers.interpolation.reference import keyframe_result_from_truth
    from solvers.scenes.cameras import static_camera
    from solvers.scenes.capture_builder import make_capture
    from solvers.scenes.motions import procedural_jump, procedural_walk
    m = procedural_jump(fps=fps) if motion == "jump" else procedural_walk(fps=fps, steps=2)
    doc, truth = make_capture(m, static_camera(m), keyframes=keyframes, noise_px=0.0,
                              track_noise_px=noise, seed=seed)
    capture = parse_capture(doc)
    return doc, capture, truth, keyframe_result_from_truth(capture, truth)


def with_keyframe(doc, frame):
    """A copy of the capture document ``doc`` with ``frame`` a keyframe of its first actor
    (a secondary keyframe: that frame's observations become key annotations)."""
    import copy
    doc = copy.deepcopy(doc)
    actor = doc["actors"][0]
    actor["keyframes"] = sorted(actor["keyframes"] + [frame])
    for o in actor["observations"]:
        if o["frame"] == frame:
            o["source"] = "key"
    return doc


def solve(capture, keyframes, **settings):
    from solvers.interpolation.pipeline import interpolate
    from solvers.interpolation.problem import Settings
    log = Log()
    result = interpolate(capture, keyframes, log, Settings(**settings))
    return result, log


@pytest.fixture(scope="module")
def jump():
    doc, capture, truth, kr = make_scene()
    result, log = solve(capture, kr)
    return doc, capture, truth, kr, result, log


# -- building blocks -----------------------------------------------------------------

def test_spline_reproduces_cubics_with_exact_derivatives():
    from solvers.interpolation import bspline
    dt = 1.0 / 30.0
    for fpc, breaks in ((1.0, ()), (2.0, ()), (1.0, (4.5, 9.5))):
        knots = bspline.knot_vector(14, fpc, breaks)
        # the same spline sampled at quarter frames: enough samples to pin every control
        B0, B1, B2 = bspline.basis_from_knots(4.0 * knots, 53, dt / 4.0)
        t = np.arange(53) * dt / 4.0
        p = 0.3 - 1.2 * t + 4.0 * t ** 2 - 7.0 * t ** 3
        c = np.linalg.lstsq(B0, p, rcond=None)[0]
        assert np.allclose(B0 @ c, p, atol=1e-10)
        assert np.allclose(B1 @ c, -1.2 + 8.0 * t - 21.0 * t ** 2, atol=1e-7)
        assert np.allclose(B2 @ c, 8.0 - 42.0 * t, atol=1e-5)
        assert np.allclose(B0.sum(axis=1), 1.0)
        # clamped: the ends are the first and last controls
        assert B0[0, 0] == pytest.approx(1.0) and B0[-1, -1] == pytest.approx(1.0)


def ground_generalized_forces(q, L, sole, forces):
    """The numpy twin of the frame model's ground forces: ``J^T f`` (37,) of ``forces`` (6, 3)
    (N) at ``framemodel.APPLY_POINTS`` as body-fixed points of the feet (the sole points
    below their joints, the toe tips at ``tip_position``), and those points (6, 3).
    ``sole``: the frame Functions' four numbers."""
    from solvers.interpolation import framemodel
    X = forward_kinematics(q, L)
    R = segment_orientations(q, L)
    ext, where = np.zeros(37), []
    for k, p in enumerate(framemodel.APPLY_POINTS):
        joint = framemodel.TIP_OF.get(p, p)
        side = joint[-2:]
        h = sole[0] if joint.startswith("ankle") else sole[1]
        c = X[P[joint]] - [0.0, 0.0, h]
        if p in framemodel.TIP_OF:
            c = framemodel.tip_position(X[P[joint]], X[P["ankle" + side]], L, side, h, sole[2], sole[3])
        offset = R["metatarsal" + side].T @ (c - X[P[joint]])
        ext = ext + dynamics.contact_jacobian(q, L, joint, offset=offset).T @ forces[k]
        where.append(c)
    return ext, np.array(where)


def test_frame_model_equals_dynamics_with_contact_jacobians():
    """The casadi frame model against the numpy twin of solvers.dynamics (1e-8)."""
    from solvers.interpolation import dynamics_link, framemodel
    from solvers.skeleton import default_bone_lengths
    values = framemodel.frame_functions(("wrist.R",)).values
    L = default_bone_lengths(1.7)
    prm = dynamics_link.body_parameters(L, 65.0)
    mg = 65.0 * G
    mu = 0.8
    rng = np.random.default_rng(3)
    D = framemodel.friction_basis(mu)
    cam = framemodel.camera_vector(np.eye(3), [0, 0, 5.0], 900.0, [320, 240])
    # bare feet and shoes: the toe tip's reach is the fourth number of ``sole``
    bare = [0.07, 0.02, 0.02, framemodel.TOE_TIP_FRACTION]
    shod = [0.10, 0.05, 0.05, framemodel.SHOE_TIP_FRACTION]
    for sole in (bare, bare, shod):
        q, qd, qdd = rng.normal(size=37) * 0.3, rng.normal(size=37), rng.normal(size=37) * 3
        beta = rng.uniform(size=(framemodel.N_APPLY, 4)) * 0.1
        ff = rng.normal(size=3) * 0.1
        z = np.concatenate([q, qd, qdd, beta.ravel(), ff])
        _, u, root, Pv = [np.asarray(v).ravel() for v in values(z, L, prm, sole, mu, mg, cam)]
        X = forward_kinematics(q, L)
        ext = dynamics.contact_jacobian(q, L, "wrist.R").T @ (mg * ff)
        ext = ext + ground_generalized_forces(q, L, sole, mg * np.einsum("ij,kj->ki", D, beta))[0]
        tau = dynamics.inverse_dynamics(q, qd, qdd, L, prm) - ext
        assert np.allclose(u, tau[6:], atol=1e-8)
        assert np.allclose(root * mg, tau[:6], atol=1e-8)
        assert np.allclose(Pv.reshape(18, 3), X, atol=1e-12)


def test_program_derivatives_match_finite_differences():
    from dataclasses import replace
    from solvers.interpolation import problem as pr
    from solvers.interpolation.layout import Layout, initial_guess
    from solvers.interpolation.oracle import Oracle
    from solvers.interpolation.transcription import initial_forces
    _, capture, truth, kr = make_scene(keyframes=5)
    prob = pr.build_problem(capture, kr, "athlete")
    seg = prob.segment(0)
    seg.ground = [replace(g, target=None) if i == 0 else g for i, g in enumerate(seg.ground)]
    lay = Layout(seg, prob.dt, prob.settings)
    orc = Oracle(prob, seg, lay)
    x = initial_guess(prob, seg, lay)
    orc.x_target0 = x[lay.n_ctrl + lay.n_force:].copy()
    initial_forces(orc, x)
    x = x + np.random.default_rng(0).normal(size=x.size) * 1e-3
    _, grad = orc.grad_f(x)
    _, jd = orc.jac_g(x)
    J = orc.J_sp.copy()
    J.data = jd
    J = J.toarray()
    rng = np.random.default_rng(1)
    cols = np.concatenate([rng.choice(lay.n_ctrl, 12, replace=False),
                           lay.n_ctrl + rng.choice(lay.n_force, 6, replace=False),
                           np.arange(lay.n_ctrl + lay.n_force, lay.nx)])
    assert lay.nx > lay.n_ctrl + lay.n_force          # an unknown contact place is a variable
    eps = 1e-6
    for i in cols:
        e = np.zeros_like(x)
        e[i] = eps
        fd = (orc.f(x + e) - orc.f(x - e)) / (2 * eps)
        assert fd == pytest.approx(grad[i], rel=1e-5, abs=1e-5)
        dg = (orc.g(x + e) - orc.g(x - e)) / (2 * eps)
        assert np.allclose(dg, J[:, i], atol=1e-5)


def test_distance_and_fixed_contact_rows_match_finite_differences():
    """The contact rows' Jacobian, gathered entry by entry, on a distance constraint (two
    points, an unknown length) and a fixed contact (an unknown place), not only ground."""
    from solvers.interpolation import problem as pr
    from solvers.interpolation.layout import Layout, initial_guess
    from solvers.interpolation.oracle import CONTACT_SCALE, Oracle
    doc, _, _, _ = make_scene(keyframes=5)
    doc = copy.deepcopy(doc)
    doc["actors"][0]["contacts"] += [
        {"kind": "distance", "points": ["wrist.L", "wrist.R"], "start": 1, "end": 12},
        {"kind": "fixed", "point": "wrist.R", "start": 3, "end": 8}]
    from solvers.interpolation.reference import keyframe_result_from_truth
    capture = parse_capture(doc)
    _, _, truth, _ = make_scene(keyframes=5)
    kr = keyframe_result_from_truth(capture, truth)
    prob = pr.build_problem(capture, kr, "athlete")
    seg = prob.segment(0)
    assert seg.distance and seg.fixed
    lay = Layout(seg, prob.dt, prob.settings)
    orc = Oracle(prob, seg, lay)
    x = initial_guess(prob, seg, lay)
    x = x + np.random.default_rng(4).normal(size=x.size) * 1e-3
    _, jd = orc.jac_g(x)
    J = orc.J_sp.copy()
    J.data = jd
    J = J.toarray()
    rows = slice(6 * seg.n, 6 * seg.n + orc.n_contact)
    dist_rows = 6 * seg.n + np.flatnonzero(orc.cr_kind == 3)
    assert len(dist_rows) and np.abs(J[dist_rows, :lay.n_ctrl]).max() > 0
    cols = np.concatenate([np.random.default_rng(5).choice(lay.n_ctrl, 40, replace=False),
                           np.arange(lay.n_ctrl + lay.n_force, lay.nx)])
    eps = 1e-6
    for i in cols:
        e = np.zeros_like(x)
        e[i] = eps
        dg = (orc.g(x + e) - orc.g(x - e)) / (2 * eps)
        assert np.allclose(dg[rows], J[rows, i], atol=1e-5 * CONTACT_SCALE), i


def test_hessian_pattern_holds_every_gauss_newton_entry():
    from solvers.interpolation import problem as pr
    from solvers.interpolation.layout import Layout, initial_guess
    from solvers.interpolation.oracle import Oracle
    _, capture, truth, kr = make_scene(keyframes=5)
    prob = pr.build_problem(capture, kr, "athlete")
    seg = prob.segment(1)
    lay = Layout(seg, prob.dt, prob.settings)
    orc = Oracle(prob, seg, lay)
    x = initial_guess(prob, seg, lay)
    c = orc.evaluate(x, True)
    Ju = orc._z_to_window(c["J_u"])
    H = np.matmul(Ju.transpose(0, 2, 1), Ju)
    Jp = orc._q_to_window(c["J_proj"])
    H[:, :lay.W_ctrl, :lay.W_ctrl] += np.matmul(Jp.transpose(0, 2, 1), Jp)
    inside = np.zeros(H.shape, bool)
    inside[orc.h_t, orc.h_a, orc.h_b] = True
    inside |= inside.transpose(0, 2, 1)
    valid = (lay.win_x[:, :, None] >= 0) & (lay.win_x[:, None, :] >= 0)
    assert np.abs(H[valid & ~inside]).max(initial=0.0) == 0.0
    assert orc.H_sp.nnz < 0.8 * sum(int(v.sum()) ** 2 for v in (lay.win_x >= 0)) / 2


def test_out_of_plane_and_clavicle_dofs_get_their_own_pull_in_value_gradient_and_hessian():
    from solvers.interpolation import problem as pr
    from solvers.interpolation.layout import Layout, initial_guess
    from solvers.interpolation.oracle import Oracle
    _, capture, truth, kr = make_scene(keyframes=5)
    only_prior = dict(image_weight=0.0, torque_weight=0.0, accel_weight=0.0, force_weight=0.0,
                      contact_soft_ends_s=0.0, toe_roll_s=0.0)
    oop = pr.out_of_plane_dofs()
    assert {DOF_NAMES[i] for i in oop} >= {"femur.L.abduct", "humerus.R.twist", "back.bend",
                                           "metatarsal.L.toe_out"}
    assert not {"femur.L.flex", "tibia.R.flex", "root.tx"} & {DOF_NAMES[i] for i in oop}
    rng = np.random.default_rng(3)
    # each weight alone: the value must count its own dofs and none of the others
    for w_in, w_out, w_cl in ((10.0, 0.0, 0.0), (0.0, 100.0, 0.0), (0.0, 0.0, 30.0)):
        prob = pr.build_problem(capture, kr, "athlete",
                                pr.Settings(prior_weight=w_in, out_of_plane_prior_weight=w_out,
                                            clavicle_prior_weight=w_cl, swing_prior_weight=None,
                                            **only_prior))
        seg = prob.segment(1)
        lay = Layout(seg, prob.dt, prob.settings)
        orc = Oracle(prob, seg, lay, physics=False)
        x = initial_guess(prob, seg, lay)
        orc.x_target0 = x[lay.n_ctrl + lay.n_force:].copy()
        dx = np.zeros_like(x)
        dx[:lay.n_ctrl] = rng.normal(size=lay.n_ctrl) * 0.05
        Q = orc.evaluate(x + dx)["Q"][0]
        dev = (Q - seg.key_interpolation()) ** 2
        weights = np.full(len(DOF_NAMES), w_in)
        weights[oop] = w_out
        weights[pr.clavicle_dofs()] = w_cl
        assert orc.f(x + dx) == pytest.approx(float(np.sum(weights * dev)), rel=1e-9)
        # a quadratic: the gradient's change is the constant Hessian times the step
        H = orc.H_const.tocsr()
        g1, g0 = orc.gradient(x + dx), orc.gradient(x)
        assert np.allclose((g1 - g0)[:lay.n_ctrl], (H @ dx)[:lay.n_ctrl], rtol=1e-7, atol=1e-9)
    with pytest.raises(ValueError, match="out_of_plane_prior_weight"):
        pr.Settings(out_of_plane_prior_weight=-1.0).validate()


# -- the stage on a jump ---------------------------------------------------------------

def test_jump_obeys_physics_and_fits_the_images(jump):
    doc, capture, truth, kr, result, log = jump
    from solvers.interpolation.reference import linear_interpolation
    a = result.actors[0]
    d = a.diagnostics
    assert a.converged, d["message"]
    assert list(a.frames) == list(range(capture.actors[0].keyframes[0], capture.actors[0].keyframes[-1] + 1))
    keys = np.array(capture.actors[0].keyframes)
    q_lin = linear_interpolation(keys, truth.q[keys - 1], a.frames)
    err = np.linalg.norm(a.joints_world - truth.points, axis=-1).mean()
    err_lin = np.linalg.norm(forward_kinematics(q_lin, truth.lengths) - truth.points, axis=-1).mean()
    assert err < 0.6 * err_lin
    assert d["reprojection_px_mean"] < 4.0
    mg = a.mass_kg * G
    assert d["root_residual_force_N_max"] < 0.005 * mg
    assert d["contact_slide_mm_mean"] < 1.0
    assert d["ground_penetration_mm_max"] < 1.0
    assert d["flight_com_acceleration_error_max"] is not None
    assert d["flight_com_acceleration_error_max"] < 0.1 * G
    assert all(s["status"] == "converged" for s in d["segments"])
    assert d["resimulation_qdd_defect_max"] < 1.0
    assert set(d["timings_s"]) >= {"solve", "interpolation"}
    # how the frame Functions ran: the virtual machine here (no videomocap_frames on the path)
    from solvers.interpolation import framemodel
    assert d["frame_functions"] == framemodel.frame_mode() and d["frame_functions"].startswith(
        ("virtual machine", "compiled"))
    # key poses are held
    for k in keys:
        i = int(k) - int(a.frames[0])
        assert np.allclose(a.dof_values[i], truth.q[k - 1], atol=1e-9)


def test_one_state_forward_dynamics_equals_the_batched_one(jump):
    """The open-loop simulation's buffered one-state path gives the batched numbers."""
    from solvers.interpolation import framemodel
    from solvers.interpolation import problem as pr
    from solvers.interpolation.init import solve_with_start
    from solvers.interpolation.resimulate import _ForwardDynamics
    _, capture, _, kr, _, _ = jump
    prob = pr.build_problem(capture, kr, "athlete")
    sol = solve_with_start(prob, Log())[0]
    fd = _ForwardDynamics(prob, sol.fixed_points, 1)
    cam = np.zeros((framemodel.N_CAM, 1))
    cam[11] = cam[12] = 1.0
    for t in (0, len(sol.frames) // 2, len(sol.frames) - 1):
        args = (sol.q[t:t + 1], sol.qd[t:t + 1], sol.u[t:t + 1], sol.z_forces[t:t + 1], cam)
        a, b = fd.qdd(*args), fd.qdd1(*args)
        assert a.shape == b.shape == (1, 37) and np.all(np.isfinite(a))
        assert np.allclose(a, b, rtol=1e-12, atol=1e-9)


def test_jump_forces_carry_the_body(jump):
    """Contact forces explain the whole-body motion: the world force that inverse dynamics
    (the numpy twin) needs at the root equals their sum, frame by frame."""
    doc, capture, truth, kr, result, log = jump
    from solvers.interpolation import problem as pr
    from solvers.interpolation.init import solve_with_start
    prob = pr.build_problem(capture, kr, "athlete")
    sols = solve_with_start(prob, Log())          # as the pipeline solves them
    mg = prob.mass_kg * G
    a = result.actors[0]
    total = np.zeros((len(a.frames), 3))
    for cf in a.contact_forces:
        assert cf.point in names.FOOT_CONTACT_POINTS
        total[cf.frames - a.frames[0]] += cf.force
        assert np.all(cf.force[:, 2] >= -1e-4)                  # the ground pushes, never pulls (0.1 mN)
        # applied on the floor, or (a soft contact end above it) pushing next to nothing
        assert np.all((np.abs(cf.position[:, 2]) < 1e-3) | (cf.force[:, 2] < 0.01 * mg))
    for sol in sols:
        tau = dynamics.inverse_dynamics(sol.q, sol.qd, sol.qdd, prob.lengths, prob.params)
        force = sol.forces.sum(axis=1)
        assert np.abs(force - tau[:, :3]).max() < 0.005 * mg
        rows = sol.frames[:-1] - a.frames[0]
        assert np.allclose(total[rows], force[:-1], atol=1e-6 * mg)
    assert total[:, 2].max() > 1.2 * mg                        # the push-off
    # the one-frame spikes the diagnostics report are those of the result's own forces
    from solvers.interpolation.force_spikes import force_spikes
    touching = np.zeros(len(a.frames), bool)
    for cf in a.contact_forces:
        touching[cf.frames - a.frames[0]] = True
    spikes = [int(a.frames[i]) for i in force_spikes(total[:, 2] / mg, touching)]
    assert a.diagnostics["contact_force_spike_frames"] == spikes
    warned = any("single frames" in w for w in a.diagnostics["warnings"])
    assert warned == bool(spikes)
    # over the clip the forces carry what the centre of mass' motion needs (weight_balance.py)
    from solvers.interpolation.weight_balance import WEIGHT_BALANCE_TOL, weight_balance
    com = dynamics.com_position(a.dof_values, prob.lengths, prob.params)[:, 2]
    carried, needed, _ = weight_balance(total[:, 2] / mg, com, prob.dt, G)
    assert a.diagnostics["contact_force_weight_carried"] == pytest.approx(carried, abs=1e-4)
    assert a.diagnostics["contact_force_weight_needed"] == pytest.approx(needed, abs=1e-4)
    assert abs(carried - needed) < WEIGHT_BALANCE_TOL
    assert not any("where the motion needs" in w for w in a.diagnostics["warnings"])
    assert a.torque_names == list(ACTUATED_DOF_NAMES)
    assert a.dof_names == list(DOF_NAMES)
    assert np.all(np.isfinite(a.torque_values)) and np.abs(a.torque_values).max() > 10.0


def test_result_document_round_trips(jump, tmp_path):
    doc, capture, truth, kr, result, log = jump
    path = tmp_path / "result.json"
    save_result(str(path), result)
    back = load_result(str(path))
    a, b = result.actors[0], back.actors[0]
    assert b.converged
    assert np.allclose(a.joints_world, b.joints_world)
    assert np.allclose(np.linalg.norm(b.root_quaternion_wxyz, axis=1), 1.0)
    assert "_cameras" not in b.extra and b.extra["sole_heights_m"]["ankle"] > 0


def test_progress_is_reported_per_segment():
    doc, capture, truth, kr = make_scene()
    seen = []
    from solvers.interpolation.pipeline import interpolate
    interpolate(capture, kr, Log(progress=lambda f, t: seen.append((f, t))))
    texts = [t for _, t in seen]
    assert any("segment 1/3" in t for t in texts) and any("segment 3/3" in t for t in texts)
    fr = [f for f, _ in seen]
    assert fr == sorted(fr) and fr[-1] <= 1.0


def test_keyframe_in_flight_splits_or_joins_its_segments():
    """Keyframe 21 lies in the flight (19..23): by default it splits segments like any other;
    with ``join_flights`` the segments on both sides form one program, the key pose held."""
    from solvers.interpolation import problem as pr
    doc, capture, truth, kr = make_scene(keyframes=[1, 13, 21, 37])
    assert pr.build_problem(capture, kr, "athlete").n_segments == 3
    prob = pr.build_problem(capture, kr, "athlete", pr.Settings(join_flights=True))
    assert prob.n_segments == 2 and prob.segment_frames(1) == (13, 37)
    seg = prob.segment(1)
    assert [t for t, _ in seg.interior_keys] == [8]


def test_flight_arc_out_of_reach_falls_back_to_pieces():
    """With its balls held on the floor to the last frame (``toe_roll_s`` 0) the procedural
    take-off cannot launch an arc through the true key pose in flight: the joined segment
    fails, its pieces are solved apart, the result says so and converges.  Rolling onto
    its toes (the default) it can, and the flight is one segment, with a walker's light
    force weight: with a flier's (``problem.FLIGHT_FORCE_WEIGHT`` and its stiffer soft
    ends) the joined arc stalls with 4.9 % of the body weight left at the root (measured),
    and this take-off too is solved in pieces."""
    doc, capture, truth, kr = make_scene(keyframes=[1, 13, 21, 37])
    result, log = solve(capture, kr, max_iter=60, join_flights=True, toe_roll_s=0.0)
    a = result.actors[0]
    d = a.diagnostics
    assert a.converged, d["message"]
    assert [s["frames"] for s in d["segments"]] == [[1, 13], [13, 21], [21, 37]]
    assert any("solved apart" in w for w in d["warnings"])
    assert np.allclose(a.dof_values[20], truth.q[20], atol=1e-9)
    rolled, _ = solve(capture, kr, max_iter=60, join_flights=True, force_weight=1e-3)
    d = rolled.actors[0].diagnostics
    assert rolled.actors[0].converged, d["message"]
    assert [s["frames"] for s in d["segments"]] == [[1, 13], [13, 37]]
    assert not any("solved apart" in w for w in d["warnings"])


# -- hard cases: a clear status and message, never success --------------------------------

def _with_contacts(doc, contacts):
    doc = copy.deepcopy(doc)
    doc["actors"][0]["contacts"] = contacts
    return parse_capture(doc)


def test_no_contacts_is_a_flight_too_long():
    doc, capture, truth, kr = make_scene()
    result, log = solve(_with_contacts(doc, []), kr)
    a = result.actors[0]
    assert not a.converged and not result.converged
    assert a.status == "flight_too_long"
    assert "mark the ground contacts" in a.diagnostics["message"]
    assert log.count("ERROR") == 1
    assert a.joints_world.shape == (len(a.frames), 18, 3)     # the motion is still there to show


def test_contact_marked_in_flight_at_a_keyframe_is_off_the_floor():
    doc, capture, truth, kr = make_scene(keyframes=[1, 13, 21, 37])
    contacts = doc["actors"][0]["contacts"] + [{"kind": "ground", "point": "toe.L", "start": 20, "end": 22}]
    result, _ = solve(_with_contacts(doc, contacts), kr)
    a = result.actors[0]
    assert a.status == "contact_off_floor"
    assert "toe.L" in a.diagnostics["message"] and "above the floor" in a.diagnostics["message"]


def test_moving_stationary_contact_is_refused():
    doc, capture, truth, kr = make_scene(keyframes=[1, 13, 25, 37])
    contacts = [c for c in doc["actors"][0]["contacts"] if c["point"] != "ankle.L"]
    # the heel in contact from the start to after landing: keyframes 1 and 25 put it apart
    contacts.append({"kind": "ground", "point": "ankle.L", "start": 1, "end": 37})
    result, _ = solve(_with_contacts(doc, contacts), kr, max_sole_gap_m=1.0)
    a = result.actors[0]
    assert a.status == "contact_moves"
    assert "ankle.L" in a.diagnostics["message"] and "apart" in a.diagnostics["message"]


def test_refitted_key_poses_may_disagree_more_on_a_contact_than_held_ones():
    """Held key poses must agree on a stationary foot to ``max_contact_shift_m``;
    refitted ones move by about their depth width with the motion, so 6 cm apart is
    still one footprint for them, and 9 cm is not."""
    from types import SimpleNamespace

    from solvers.interpolation.problem import ProblemError, Settings, _contacts
    from solvers.scenes import procedural_walk
    m = procedural_walk(seed=0)
    on = np.flatnonzero(m.ground_contacts["ankle.L"])
    ka = int(on[0])
    kb = ka
    while kb + 1 < m.n_frames and m.ground_contacts["ankle.L"][kb + 1]:
        kb += 1          # the end of the heel's first phase
    assert kb - ka >= 5
    sole = m.sole_heights
    actor = SimpleNamespace(contacts=[SimpleNamespace(kind="ground", points=("ankle.L",), start=ka + 1,
                                                      end=kb + 1)])

    def contacts(shift_m, key_poses):
        q = m.q[[ka, kb]].copy()
        q[1, 0] += shift_m          # the second key pose's root moved along x
        settings = Settings(key_poses=key_poses)
        return _contacts(actor, np.arange(1, m.n_frames + 1), np.array([ka + 1, kb + 1]), q, m.lengths,
                         sole, settings, [])

    assert contacts(0.0, "hard")[0][0].target is not None
    for key_poses, ok in (("hard", False), ("refit", True), ("soft", True)):
        if ok:
            contacts(0.06, key_poses)
        else:
            with pytest.raises(ProblemError, match="apart"):
                contacts(0.06, key_poses)
    with pytest.raises(ProblemError, match="apart"):
        contacts(0.09, "refit")


def test_a_solve_that_stops_early_is_not_success():
    doc, capture, truth, kr = make_scene()
    result, log = solve(capture, kr, max_iter=2)
    a = result.actors[0]
    assert a.status == "not_converged"
    assert "stopped" in a.diagnostics["message"] and "keyframe" in a.diagnostics["message"]
    assert any(s["status"] == "not_converged" for s in a.diagnostics["segments"])


def test_observations_far_from_any_physical_motion_are_a_poor_fit():
    doc, capture, truth, kr = make_scene()
    doc = copy.deepcopy(doc)
    for o in doc["actors"][0]["observations"]:
        if o["source"] == "track" and 15 <= o["frame"] <= 24:
            o["uv"] = [o["uv"][0] + 25.0 * (o["frame"] - 14), o["uv"][1]]    # the actor slides off
    result, _ = solve(parse_capture(doc), kr)
    a = result.actors[0]
    assert not a.converged
    assert a.status in ("poor_fit", "contact_off_floor")
    assert a.diagnostics["message"]


def test_cancel_stops_the_stage():
    doc, capture, truth, kr = make_scene()
    from solvers.interpolation.pipeline import interpolate
    stop = threading.Event()
    stop.set()
    with pytest.raises(Cancelled):
        interpolate(capture, kr, Log(cancel=stop))


def test_contact_without_keyframe_is_placed_from_the_images():
    doc, capture, truth, kr = make_scene("walk", keyframes=3)
    from solvers.interpolation import problem as pr
    prob = pr.build_problem(capture, kr, "athlete")
    free = [ph for ph in prob.ground if ph.target is None]
    assert free
    result, log = solve(capture, kr)
    a = result.actors[0]
    assert a.converged, a.diagnostics["message"]
    assert any("no keyframe" in t for _, t in log.messages)
    for ph in free:
        i0, i1 = ph.start - int(a.frames[0]), ph.end - int(a.frames[0]) + 1
        p = a.joints_world[i0:i1, P[ph.point]]
        assert np.ptp(p[:, 0]) < 2e-3 and np.ptp(p[:, 1]) < 2e-3          # stationary
        h = prob.sole_height(ph.point)
        # on the floor (with soft contact ends, Settings.contact_soft_ends_s, a weight
        # transfer's first and last frames may be above it)
        assert np.allclose(p[1:-1, 2], h, atol=1e-3) and np.all(p[:, 2] > h - 1e-3)
        true = truth.points[ph.start - 1:ph.end, P[ph.point]]
        assert np.linalg.norm(p.mean(0)[:2] - true.mean(0)[:2]) < 0.08


# -- the command line ------------------------------------------------------------------------

def test_reconstruct_command_runs_the_interpolation(tmp_path):
    import json
    doc, capture, truth, kr = make_scene()
    cap_path = tmp_path / "capture.json"
    cap_path.write_text(json.dumps(doc))
    out = tmp_path / "result.json"
    registry = {"keyframes": lambda c, log: kr,
                "interpolation": "solvers.interpolation.pipeline:interpolate"}
    status = cli.main(["reconstruct", str(cap_path), "-o", str(out)], registry=registry,
                      stdout=io.StringIO(), stderr=io.StringIO())
    assert status == cli.EXIT_OK
    assert load_result(str(out)).converged
    bad = dict(doc)
    bad["actors"] = [dict(doc["actors"][0], contacts=[])]
    cap_path.write_text(json.dumps(bad))
    err = io.StringIO()
    out2 = tmp_path / "failed.json"
    status = cli.main(["reconstruct", str(cap_path), "-o", str(out2)], registry=registry,
                      stdout=io.StringIO(), stderr=err)
    assert status == cli.EXIT_FAILED and not out2.exists()
    assert "flight_too_long" in err.getvalue()
