"""The starting motion of the interpolation (``solvers.interpolation.init``).

Scenes: a standing pose that swings its right leg and arm out and back between
two equal key poses (what a linear interpolation cannot see), seen by a static
camera with 1 px tracking noise, the left foot on the ground throughout; and the
DeepMimic run of table 1 (skipped without the evaluation data).  No test is
timed (the cost: ``docs/design/interpolation.md``, "Starting motion").
"""

import importlib.util
import os
from pathlib import Path

import numpy as np
import pytest

from solvers import names
from solvers.formats import parse_capture
from solvers.skeleton import DOF_INDEX, DOF_LOWER, DOF_UPPER, forward_kinematics

ROOT = Path(__file__).resolve().parents[2]
P = names.POINT_INDEX


pytestmark = pytest.mark.usefixtures("private_function_cache")


def swing_problem(offsets, frames=21, noise=1.0, azimuth_deg=30.0):
    """Problem of a standing pose plus ``offsets`` (dof -> amplitude, rad) * sin(pi t):
    equal key poses at the first and last frame, the left foot in ground contact."""
    from solvers.interpolation.problem import Settings, build_problem
    from solvers.interpolation.reference import keyframe_result_from_truth
    from solvers.scenes.cameras import static_camera
    from solvers.scenes.capture_builder import make_capture
    from solvers.scenes.motions import Motion, procedural_jump
    stand = procedural_jump(fps=30.0)
    q = np.repeat(stand.q[:1], frames, axis=0)
    s = np.sin(np.pi * np.arange(frames) / (frames - 1))
    for dof, amp in offsets.items():
        q[:, DOF_INDEX[dof]] += amp * s
    X = forward_kinematics(q, stand.lengths)
    on = np.ones(frames, bool)
    m = Motion("swing", 30.0, X, q, stand.lengths, stand.sole_heights,
               {"ankle.L": on, "toe.L": on}, stand.mass_kg, stand.height_m)
    doc, truth = make_capture(m, static_camera(m, azimuth_deg=azimuth_deg), keyframes=[1, frames], noise_px=0.0,
                              track_noise_px=noise, seed=0)
    capture = parse_capture(doc)
    kr = keyframe_result_from_truth(capture, truth)
    return build_problem(capture, kr, capture.actors[0].name, Settings()), truth


def joint_error_cm(q, truth, frames):
    X = forward_kinematics(q, truth.lengths)
    return float(np.linalg.norm(X - truth.points[frames - 1], axis=-1).mean()) * 100.0


@pytest.fixture(scope="module")
def swing():
    from solvers.interpolation.init import propagated_motion
    # seen from the side: a front view cannot tell a leg swung forward from one swung back
    prob, truth = swing_problem({"femur.R.flex": 0.9, "tibia.R.flex": 0.8, "humerus.R.flex": 1.2},
                                azimuth_deg=90.0)
    return prob, truth, propagated_motion(prob)


def test_start_follows_a_swing_the_linear_interpolation_misses(swing):
    from solvers.interpolation.reference import linear_interpolation
    prob, truth, q = swing
    q_lin = linear_interpolation(prob.key_frames, prob.key_q, prob.frames)
    assert np.allclose(q_lin, q_lin[0])                       # equal key poses: no motion at all
    e_lin = joint_error_cm(q_lin, truth, prob.frames)
    e = joint_error_cm(q, truth, prob.frames)
    assert e_lin > 6.0
    assert e < 0.4 * e_lin
    mid = len(q) // 2
    q_true = truth.q[prob.frames - 1]
    for dof in ("femur.R.flex", "tibia.R.flex", "humerus.R.flex"):
        d = DOF_INDEX[dof]
        swing_true = q_true[mid, d] - q_true[0, d]
        assert (q[mid, d] - q[0, d]) > 0.5 * swing_true, dof


def test_start_holds_the_key_poses_and_the_contacts(swing):
    prob, truth, q = swing
    for k, kq in zip(prob.key_frames, prob.key_q):
        assert np.array_equal(q[prob.index(k)], kq)
    X = forward_kinematics(q, prob.lengths)
    for ph in prob.ground:
        assert ph.point in ("ankle.L", "toe.L")
        place = X[prob.index(ph.start), P[ph.point]]
        path = X[prob.index(ph.start):prob.index(ph.end) + 1, P[ph.point]]
        assert np.max(np.linalg.norm(path - place, axis=1)) < 0.005      # within 5 mm
        assert np.max(np.abs(path[:, 2] - prob.sole_height(ph.point))) < 0.005
    # the swinging foot stays above the floor
    for point in ("ankle.R", "toe.R"):
        assert np.min(X[:, P[point], 2] - prob.sole_height(point)) > -0.005


def test_start_stays_within_the_joint_limits():
    from solvers.interpolation.init import propagated_motion
    # the images show the right knee hyperextended by 35 degrees, past its limit (-8)
    prob, truth = swing_problem({"tibia.R.flex": -0.9, "femur.R.flex": 0.5}, azimuth_deg=90.0)
    d = DOF_INDEX["tibia.R.flex"]
    assert np.min(truth.q[:, d]) < DOF_LOWER[d] - 0.3
    q = propagated_motion(prob)
    lo = np.minimum(DOF_LOWER, prob.key_q.min(axis=0))
    hi = np.maximum(DOF_UPPER, prob.key_q.max(axis=0))
    assert np.all(q >= lo - 1e-12) and np.all(q <= hi + 1e-12)
    # it followed the images up to the limit
    assert np.min(q[:, d]) < DOF_LOWER[d] + 0.05


def test_starting_motion_options(swing):
    from dataclasses import replace
    from solvers.interpolation import init
    prob, truth, q = swing
    assert init.starting_motion(prob, "linear") is None
    # the "no image" comparison gets no start fitted to the images
    assert init.starting_motion(replace(prob, settings=replace(prob.settings, image_weight=0.0))) is None
    assert np.allclose(init.starting_motion(prob), q)
    with pytest.raises(ValueError, match="start"):
        init.starting_motion(prob, "cubic")
    with pytest.raises(ValueError, match="start"):
        init.solve_with_start(prob, None, start="cubic")


def _benchmark():
    spec = importlib.util.spec_from_file_location("bench_interpolation", ROOT / "benchmarks" / "interpolation.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.mark.skipif(not (Path(os.environ.get("VIDEOMOCAP_EVALDATA") or ROOT.parent / "shared" / "evaldata")
                         / "deepmimic" / "humanoid3d_run.txt").is_file(), reason="evaluation data absent")
def test_run_of_table_1_improves():
    """The DeepMimic run (24 frames, keyframes at 1 and 24): from the linear start the
    solution reprojects far above the noise, the propagated start reaches a lower
    objective and a smaller 3D error."""
    from solvers.interpolation.pipeline import interpolate
    from solvers.log import Log
    bench = _benchmark()
    capture, truth, kr = bench.scene(bench.load("run", quick=True))
    errors, results = {}, {}
    from solvers.interpolation.problem import Settings
    for start in ("linear", "auto"):
        # the starts alone: no loosening of over-smoothed segments (test_discrepancy.py)
        res = interpolate(capture, kr, Log(), Settings(start=start, loosen_px_factor=0.0))
        a = res.actors[0]
        results[start] = a.diagnostics
        errors[start] = joint_error_cm(a.dof_values, truth, a.frames)
    assert results["auto"]["status"] == "converged"
    assert results["linear"]["reprojection_px_mean"] > 2.0 * 2.0      # 2 px noise: a wrong basin
    assert results["auto"]["reprojection_px_mean"] < results["linear"]["reprojection_px_mean"] - 1.0
    assert errors["auto"] < errors["linear"] - 5.0, errors
    assert errors["auto"] < 12.0, errors
    # the diagnostics say the segment was solved again from the images' start, and kept
    start = results["auto"]["segments"][0]["start"]
    assert start["kept"] == "propagated" and start["propagated"]["status"] == "converged"
    assert start["propagated"]["objective"] < start["linear"]["objective"]
    assert "start" not in results["linear"]["segments"][0]


@pytest.mark.skipif(not (Path(os.environ.get("VIDEOMOCAP_EVALDATA") or ROOT.parent / "shared" / "evaldata")
                         / "deepmimic" / "humanoid3d_run.txt").is_file(), reason="evaluation data absent")
def test_the_run_with_estimated_key_poses_is_refitted_from_the_images_start():
    """The same run through the keyframe stage (2 px, seed 0): step 1 of the refit, from the
    linear start, left the segment 7.6 px from its images and shortened the stride from
    1.42 to 0.95 m; solved again from the images' start it is kept (16.02 -> 14.62 cm, session
    21; the run stays ``contact_off_floor``: its key poses are 20-24 cm off along the rays)."""
    from solvers.interpolation.pipeline import interpolate
    from solvers.log import Log
    bench = _benchmark()
    capture, truth, kr = bench.scene(bench.load("run", quick=True), estimated=True)
    a = interpolate(capture, kr, Log()).actors[0]
    first = a.diagnostics["segments"][0]["refit"]["first_pass"]
    assert first["start"] == "propagated"
    ka = kr.actors[0]
    lengths = np.array([ka.bone_lengths_m[b] for b in names.BONES])
    X = forward_kinematics(a.dof_values, lengths)
    err = float(np.linalg.norm(X - truth.points[a.frames - 1], axis=-1).mean()) * 100.0
    assert err < 15.5


def test_stall_watch_stops_only_a_solve_far_from_feasible_that_no_longer_improves():
    from solvers.interpolation.transcription import _StallWatch
    lbg, ubg = np.zeros(3), np.array([0.0, 0.0, np.inf])
    watch = _StallWatch(lbg, ubg, limit=1e-3, iterations=3)
    # falling violation: never
    assert not any(watch(np.array([v, 0.0, 5.0])) for v in (1.0, 0.5, 0.2, 0.1))
    # a cycle above the limit, its best not beaten: the third repeat stops it
    assert [watch(np.array([v, 0.0, 1.0])) for v in (0.3, 0.15, 0.12)] == [False, False, True]
    # near feasibility a plateau is convergence, not a stall
    near = _StallWatch(lbg, ubg, limit=1e-3, iterations=2)
    assert not any(near(np.array([0.0, -v, 0.0])) for v in (5e-4, 6e-4, 7e-4, 8e-4, 9e-4))
    # the inequality row counts only below its bound
    ineq = _StallWatch(lbg, ubg, limit=1e-3, iterations=1)
    assert not ineq(np.array([0.0, 0.0, 100.0])) and not ineq(np.array([0.0, 0.0, 50.0]))


def test_stall_option_is_validated():
    from solvers.interpolation import problem as pr
    from solvers.interpolation.transcription import solve_segment
    prob, _ = swing_problem({"femur.R.flex": 0.3}, frames=9)
    for bad in (0, 2.5, True, -3):
        with pytest.raises(ValueError, match="stall_iterations"):
            solve_segment(prob, prob.segment(0), ipopt_options={"stall_iterations": bad})


@pytest.mark.skipif(not (Path(os.environ.get("VIDEOMOCAP_EVALDATA") or ROOT.parent / "shared" / "evaldata")
                         / "deepmimic" / "humanoid3d_walk.txt").is_file(), reason="evaluation data absent")
def test_a_cycling_solve_is_stopped_and_solved_again_from_the_images_start():
    """The DeepMimic walk of table 1, noise seed 1, its shoulders' torques at the body's scale
    (``shoulder_torque_factor`` 1, a walker's default before session 29; by default it now
    converges from the linear start): from the linear start IPOPT cycles near
    feasibility to its iteration cap; the segment is solved again from the images' start
    and kept.  (Seed 3 with the total's force rate alone cycled far from feasibility and
    was stopped by the stall rule at 45 iterations, until session 27's toe tip; seed 1
    cycled until the rolling heel and the rest heights from a foot's pivots, session 19.
    The stall rule itself: ``test_stall_watch_stops_only_a_solve_far_from_feasible_...``.)"""
    from solvers.interpolation.pipeline import interpolate
    from solvers.interpolation.problem import Settings
    from solvers.interpolation.transcription import STALL_ITERATIONS
    from solvers.log import Log
    bench = _benchmark()
    capture, truth, kr = bench.scene(bench.load("walk", quick=True), seed=1)
    res = interpolate(capture, kr, Log(), Settings(shoulder_torque_factor=1.0))
    d = res.actors[0].diagnostics
    start = d["segments"][0]["start"]
    assert d["status"] == "converged"
    assert start["kept"] == "propagated"
    assert start["linear"]["iterations"] > STALL_ITERATIONS
    assert joint_error_cm(res.actors[0].dof_values, truth, res.actors[0].frames) < 3.5
