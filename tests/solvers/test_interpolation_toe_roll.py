"""A take-off rolls onto the toes (``Settings.toe_roll_s``): over its last frames a ball of
foot contact that ends in a flight may rise about its toe tip, which keeps the ball's place
on the floor and takes the push."""

import numpy as np
import pytest

from solvers import dynamics, names
from solvers.log import Log
from solvers.skeleton import forward_kinematics
from test_interpolation import ground_generalized_forces, make_scene  # noqa: E402  (on sys.path)

pytestmark = pytest.mark.usefixtures("private_function_cache")

P = names.POINT_INDEX
G = 9.81


def problem(motion="jump", keyframes=4, **settings):
    from solvers.interpolation import problem as pr
    _, capture, truth, kr = make_scene(motion, keyframes=keyframes)
    return capture, truth, kr, pr.build_problem(capture, kr, "athlete", pr.Settings(**settings))


def oracle(prob, j):
    from solvers.interpolation.layout import Layout
    from solvers.interpolation.oracle import Oracle
    seg = prob.segment(j)
    lay = Layout(seg, prob.dt, prob.settings)
    return seg, lay, Oracle(prob, seg, lay)


def test_only_a_ball_before_a_flight_rolls():
    """The jump's balls roll over the last 0.1 s of their phases (at most half of each, and
    never where the heel is down); the walk never leaves the ground, so nothing rolls."""
    capture, truth, kr, prob = problem(toe_roll_s=0.1)
    on = prob.touching()
    rolls = prob.toe_roll()
    assert set(rolls) == {"toe.L", "toe.R"}
    k = int(np.ceil(0.1 / prob.dt - 1e-9))
    for point, frames in rolls.items():
        heel = {f for ph in prob.ground if ph.point == "ankle" + point[3:] for f in range(ph.start, ph.end + 1)}
        for f in frames:
            ph = next(p for p in prob.ground if p.point == point and p.start <= f <= p.end)
            assert ph.end - k < f <= ph.end and f > ph.start + (ph.end - ph.start) // 2 - 1
            assert not on[prob.index(ph.end) + 1]
            assert f not in heel
    assert problem(toe_roll_s=0.0)[3].toe_roll() == {}
    assert problem("walk", keyframes=3, toe_roll_s=0.1)[3].toe_roll() == {}


def test_the_tip_stays_on_the_floor_as_the_ball_rises():
    """``tip_position``: a ball at its rest puts the tip ``reach`` ahead and the sole height
    down, as before; lifted, the tip keeps to the floor under the rest, nearer below the
    ball, as far from it as a rigid foot's once the lift is past ``LIFT_SMOOTH_M``."""
    from solvers.interpolation import framemodel
    from solvers.skeleton import default_bone_lengths
    L = default_bone_lengths(1.75)
    h, rest = 0.03, 0.034                       # held key poses rest this ball 4 mm up
    floor = rest - h
    reach = framemodel.TOE_TIP_FRACTION * L[names.BONE_INDEX["metatarsal.R"]]
    radius = np.hypot(reach, h)
    ankle = np.array([0.0, 0.0, 0.08])
    half = framemodel.LIFT_SMOOTH_M / 2
    for z in (rest, rest + 0.002, rest + 0.015, floor + 0.9 * radius):
        ball = np.array([0.15, 0.0, z])
        tip = framemodel.tip_position(ball, ankle, L, ".R", h, rest)
        assert tip[2] == pytest.approx(floor, abs=1e-15)
        if z == rest:
            assert tip[0] - ball[0] == pytest.approx(reach, rel=1e-12)
        else:
            assert tip[0] - ball[0] < reach
        if z - rest > framemodel.LIFT_SMOOTH_M:
            # a rigid foot rolled up by the lift less half the smoothing
            assert np.hypot(tip[0] - ball[0], z - half - floor) == pytest.approx(radius, rel=1e-12)
    # smooth from the rest: a millimetre up moves the tip by hundredths of a millimetre
    up = framemodel.tip_position(np.array([0.15, 0.0, rest + 1e-3]), ankle, L, ".R", h, rest)
    assert abs(up[0] - 0.15 - reach) < 1e-4
    # past its reach the tip stops nearing the ball (the rows keep a rolling ball below)
    high = framemodel.tip_position(np.array([0.15, 0.0, 2 * radius]), ankle, L, ".R", h, rest)
    top = framemodel.tip_position(np.array([0.15, 0.0, 1.5 * radius]), ankle, L, ".R", h, rest)
    assert high[0] == pytest.approx(top[0], abs=1e-12) and high[0] - 0.15 > 0


def test_frame_model_applies_a_lifted_balls_push_at_its_tip():
    """The casadi frame model against the numpy twin with the balls lifted about their tips
    (1e-8): the tip's lever arm in the torques is ``tip_position``'s."""
    from solvers.interpolation import dynamics_link, framemodel
    from solvers.skeleton import default_bone_lengths
    values = framemodel.frame_functions(()).values
    L = default_bone_lengths(1.7)
    prm = dynamics_link.body_parameters(L, 65.0)
    mg = 65.0 * G
    mu = 0.8
    D = framemodel.friction_basis(mu)
    cam = framemodel.camera_vector(np.eye(3), [0, 0, 5.0], 900.0, [320, 240])
    rng = np.random.default_rng(5)
    checked = {}
    # bare feet, then shoes (the tip twice as far ahead of the ball)
    soles = ([[0.07, 0.02, 0.02, framemodel.TOE_TIP_FRACTION]] * 20
             + [[0.10, 0.05, 0.05, framemodel.SHOE_TIP_FRACTION]] * 20)
    for sole in soles:
        q = rng.normal(size=37) * 0.15
        X = forward_kinematics(q, L)
        # lift the root so that the lower ball is 1-3 cm above its sole
        q[2] += sole[1] + rng.uniform(0.01, 0.03) - min(X[P["toe.L"], 2], X[P["toe.R"], 2])
        X = forward_kinematics(q, L)
        lifted = [s for s in (".L", ".R") if sole[1] < X[P["toe" + s], 2] < 0.9 * np.hypot(
            sole[3] * L[names.BONE_INDEX["metatarsal" + s]], sole[1])]
        if not lifted:
            continue
        qd, qdd = rng.normal(size=37), rng.normal(size=37) * 3
        beta = rng.uniform(size=(framemodel.N_APPLY, 4)) * 0.1
        z = np.concatenate([q, qd, qdd, beta.ravel()])
        _, u, root, _ = [np.asarray(v).ravel() for v in values(z, L, prm, sole, mu, mg, cam)]
        ext, where = ground_generalized_forces(q, L, sole, mg * np.einsum("ij,kj->ki", D, beta))
        for tip in framemodel.TIP_OF:
            if tip[-2:] in lifted:                     # on the floor, the ball above its sole
                assert abs(where[framemodel.APPLY_POINTS.index(tip), 2]) < 1e-12
        tau = dynamics.inverse_dynamics(q, qd, qdd, L, prm) - ext
        assert np.allclose(u, tau[6:], atol=1e-8)
        assert np.allclose(root * mg, tau[:6], atol=1e-8)
        checked[sole[3]] = checked.get(sole[3], 0) + 1
    assert len(checked) == 2 and min(checked.values()) >= 5


def test_roll_rows_match_finite_differences():
    from solvers.interpolation.layout import initial_guess
    from solvers.interpolation.oracle import _BELOW, _ROLL
    from solvers.interpolation.transcription import initial_forces
    capture, truth, kr, prob = problem(toe_roll_s=0.1)
    found = 0
    for j in range(prob.n_segments):
        seg, lay, orc = oracle(prob, j)
        rows = 6 * seg.n + np.flatnonzero(np.isin(orc.cr_kind, (_ROLL, _BELOW)))
        if not len(rows):
            continue
        x = initial_guess(prob, seg, lay)
        initial_forces(orc, x)
        x = x + np.random.default_rng(0).normal(size=x.size) * 1e-3
        _, jd = orc.jac_g(x)
        J = orc.J_sp.copy()
        J.data = jd
        J = J.toarray()
        cols = np.flatnonzero(np.abs(J[rows]).sum(axis=0) > 0)
        assert len(cols) > 10
        eps = 1e-6
        for i in cols:
            e = np.zeros_like(x)
            e[i] = eps
            dg = (orc.g(x + e) - orc.g(x - e)) / (2 * eps)
            assert np.allclose(dg[rows], J[rows, i], atol=1e-6), i
        found += len(rows)
    assert found


def test_a_take_off_rolls_onto_the_toe_tip():
    """The procedural jump: its balls rise above their soles before the take-off, the tips
    keep still on the floor, the push acts there, and the motion comes nearer the truth
    than with the balls held to the last frame (measured 3.04 -> 2.83 cm)."""
    from solvers.interpolation import framemodel
    from solvers.interpolation import problem as pr
    from solvers.interpolation.pipeline import interpolate
    _, capture, truth, kr = make_scene("jump", keyframes=4)
    errors = {}
    for roll in (0.0, 0.1):
        settings = pr.Settings(toe_roll_s=roll)
        a = interpolate(capture, kr, Log(), settings).actors[0]
        assert a.converged, a.diagnostics["message"]
        lengths = np.array([a.bone_lengths_m[b] for b in names.BONES])
        X = forward_kinematics(np.asarray(a.dof_values), lengths)
        errors[roll] = float(np.linalg.norm(X - truth.points, axis=-1).mean())
        if not roll:
            continue
        prob = pr.build_problem(capture, kr, "athlete", settings)
        sole, rest = prob.sole["toe"], prob.toe_rest()
        assert a.diagnostics["contact_slide_mm_mean"] < 1.0
        for point, frames in prob.toe_roll().items():
            side = point[-2:]
            last = max(frames)
            i = last - a.frames[0]
            assert X[i, P[point], 2] > rest + 0.005             # risen
            idx = [f - a.frames[0] for f in [min(frames) - 1] + sorted(frames)]
            tips = framemodel.tip_position(X[idx, P[point]], X[idx, P["ankle" + side]], lengths, side, sole,
                                           rest)
            # still while the ball rolls; within a centimetre of the frame before, where the
            # ball may slide along its line from the lifting heel
            assert np.ptp(tips[1:, 0]) < 1e-3 and np.ptp(tips[1:, 1]) < 1e-3
            assert np.linalg.norm(tips[1:, :2] - tips[0, :2], axis=1).max() < 0.01
            assert np.all(np.abs(tips[1:, 2] - (rest - sole)) < 1e-12)
            cf = next(c for c in a.contact_forces if c.point == point)
            k = list(cf.frames).index(last)
            # the push acts at the tip on the floor
            assert np.asarray(cf.position[k])[2] == pytest.approx(rest - sole, abs=1e-3)
    assert errors[0.1] < errors[0.0]


def test_a_shod_foot_pushes_off_at_its_shoes_front():
    """An actor in shoes (``footwear_lift_m``: the add-on's Shoes, ``--shoes``; or a stated
    ball height well above the bare foot's) has its toe tip ``SHOE_TIP_FRACTION`` of the
    metatarsal ahead of the ball, in the frame Functions' ``sole`` and in the rolling rows;
    bare feet (or a lift of zero) keep ``TOE_TIP_FRACTION``; and the shod take-off still
    converges, its contacts sliding less than 1 mm."""
    from dataclasses import replace
    from solvers.interpolation import framemodel
    from solvers.interpolation import problem as pr
    from solvers.interpolation.pipeline import interpolate
    capture, truth, kr, bare = problem(toe_roll_s=0.1)

    def shod(lift):
        actor = replace(capture.actors[0], footwear_lift_m={"ankle": lift, "toe": lift})
        return replace(capture, actors=[actor] + list(capture.actors[1:]))

    assert bare.tip_fraction == framemodel.TOE_TIP_FRACTION < framemodel.SHOE_TIP_FRACTION
    no_lift = pr.build_problem(shod(0.0), kr, "athlete", pr.Settings())
    assert no_lift.tip_fraction == framemodel.TOE_TIP_FRACTION
    # measured heights include the shoe: a ball stated well above the bare foot's is shod
    from solvers.skeleton.definition import default_sole_heights
    actor = capture.actors[0]
    ball = default_sole_heights(actor.height_m)["toe"]
    for stated, expected in ((ball + 0.03, framemodel.SHOE_TIP_FRACTION),
                             (ball + 0.005, framemodel.TOE_TIP_FRACTION)):
        assert pr.tip_fraction(replace(actor, sole_heights_m={"ankle": 0.1, "toe": stated})) == expected
    assert pr.tip_fraction(replace(actor, sole_heights_m={"ankle": 0.12})) == framemodel.TOE_TIP_FRACTION
    in_shoes = pr.build_problem(shod(0.03), kr, "athlete", pr.Settings(toe_roll_s=0.1))
    assert in_shoes.tip_fraction == framemodel.SHOE_TIP_FRACTION
    assert in_shoes.frame_soles()[3] == framemodel.SHOE_TIP_FRACTION
    assert bare.frame_soles()[3] == framemodel.TOE_TIP_FRACTION
    reach = {}
    for label, prob in (("bare", bare), ("shod", in_shoes)):
        reach[label] = np.concatenate([oracle(prob, j)[2].roll_reach for j in range(prob.n_segments)])
    rolling = reach["bare"] > 0
    assert rolling.any()
    assert np.allclose(reach["shod"][rolling] / reach["bare"][rolling],
                       framemodel.SHOE_TIP_FRACTION / framemodel.TOE_TIP_FRACTION, rtol=1e-12)
    a = interpolate(shod(0.03), kr, Log(), pr.Settings()).actors[0]
    assert a.diagnostics["status"] == "converged"
    assert a.diagnostics["contact_slide_mm_mean"] < 1.0
