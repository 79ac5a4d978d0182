"""A ground contact labelled up to a held key pose where its foot has already lifted
(``Settings.contact_roll_off_s``, ``GroundPhase.rolls_off``).

The scene is the 15 fps procedural walk, keyframes 1, 9 and 16, with its left heel's
contact (frames 1-6) marked up to keyframe 9, where the heel is 3.9 cm up in its heel-off
(1.3 cm at frame 8): a loose label, as table 1's detected ones are (its walk holds a heel
4.3 cm up on its last key pose)."""

import copy

import numpy as np
import pytest

from solvers import names
from solvers.formats import parse_capture
from solvers.interpolation.reference import keyframe_result_from_truth
from test_interpolation import solve  # noqa: E402  (tests/solvers is on sys.path)

pytestmark = pytest.mark.usefixtures("private_function_cache")

J_HEEL, J_BALL = names.POINT_INDEX["ankle.L"], names.POINT_INDEX["toe.L"]


@pytest.fixture(scope="module")
def walk():
    from solvers.scenes.cameras import static_camera
    from solvers.scenes.capture_builder import make_capture
    from solvers.scenes.motions import procedural_walk
    m = procedural_walk(fps=15.0, steps=2)
    doc, truth = make_capture(m, static_camera(m), keyframes=[1, 9, 16], noise_px=0.0,
                              track_noise_px=1.0, seed=0)
    doc = copy.deepcopy(doc)
    heel = [c for c in doc["actors"][0]["contacts"] if c.get("point") == "ankle.L" and c["start"] == 1]
    assert len(heel) == 1 and heel[0]["end"] == 6
    heel[0]["end"] = 9
    capture = parse_capture(doc)
    return capture, truth, keyframe_result_from_truth(capture, truth)


def _heel_phase(prob):
    return next(ph for ph in prob.ground if ph.point == "ankle.L" and ph.start == 1)


def test_a_phase_ending_on_a_lifted_key_pose_rolls_off_and_its_heel_stands_where_the_flat_foot_puts_it(walk):
    from solvers.interpolation import problem as pr
    capture, truth, kr = walk
    sole = kr.actors[0].extra["sole_heights_m"]
    assert truth.points[truth.index(9), J_HEEL, 2] - sole["ankle"] > 0.03      # the key pose's heel is up
    prob = pr.build_problem(capture, kr, "athlete", pr.Settings())
    heel = _heel_phase(prob)
    assert heel.end == 9 and heel.rolls_off
    assert not any(ph.rolls_off for ph in prob.ground if ph is not heel)      # the ball holds on past 9
    # its place: not the rolled heel of key pose 9, but where the other key pose (1) has
    # it, where it stood in frames 1-6
    stood = truth.points[truth.index(3), J_HEEL, :2]
    rolled = truth.points[truth.index(9), J_HEEL, :2]
    assert np.linalg.norm(rolled - stood) > 0.02
    assert np.linalg.norm(heel.target[:2] - stood) < 1e-6
    assert heel.target[2] == pytest.approx(prob.sole_height("ankle.L"))
    off = pr.build_problem(capture, kr, "athlete", pr.Settings(contact_roll_off_s=0.0))
    assert not _heel_phase(off).rolls_off
    assert np.linalg.norm(_heel_phase(off).target[:2] - 0.5 * (stood + rolled)) < 1e-6
    # with no other key pose in the phase, the ball's place and the flat foot say it
    ball = next(ph for ph in prob.ground if ph.point == "toe.L" and ph.start <= 9 <= ph.end)
    alone = [pr.GroundPhase("ankle.L", 2, 9, np.array([rolled[0], rolled[1], heel.target[2]]), True), ball]
    P9 = truth.points[truth.index(9)][None]
    placed = pr._rolled_heel_places(alone, P9, [9], prob.lengths, prob.rest_heights)[0]
    assert np.linalg.norm(placed.target[:2] - stood) < 0.001
    assert placed.target[2] == heel.target[2]
    # refitted key poses move with the motion: nothing rolls off
    refit = pr.build_problem(capture, kr, "athlete", pr.Settings(key_poses="refit"))
    assert not _heel_phase(refit).rolls_off
    with pytest.raises(ValueError, match="contact_roll_off_s"):
        pr.Settings(contact_roll_off_s=-0.1).validate()


def test_the_heel_rises_before_the_lifted_key_pose_while_its_ball_stays_put(walk):
    capture, truth, kr = walk
    sole = kr.actors[0].extra["sole_heights_m"]
    rolled, _ = solve(capture, kr)
    held, _ = solve(capture, kr, contact_roll_off_s=0.0)
    X = {}
    for name, res in (("rolled", rolled), ("held", held)):
        a = res.actors[0]
        assert a.diagnostics["status"] == "converged", name
        X[name] = np.asarray(a.joints_world, float)
    i8 = truth.index(8)
    up = {k: X[k][i8, J_HEEL, 2] - sole["ankle"] for k in X}
    assert up["held"] < 0.002                       # held on the floor into the keyframe
    assert up["rolled"] > 0.005                     # rising as the motion's does (1.3 cm)
    ball = X["rolled"][truth.index(4):truth.index(10) + 1, J_BALL, :2]
    assert np.max(np.linalg.norm(ball - ball.mean(axis=0), axis=1)) < 0.001
    err = {k: float(np.linalg.norm(X[k] - truth.points, axis=-1).mean()) for k in X}
    assert err["rolled"] < err["held"]
