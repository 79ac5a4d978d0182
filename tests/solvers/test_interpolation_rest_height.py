"""Where a foot point rests in a ground contact: held key poses inside the phase say
(``problem._rest_heights``), else the stated sole height.

The scene's stated soles are put 1.5 cm below where its feet really stand, as the
loaders of table 1's recordings put them 0.5-3 cm low."""

import numpy as np
import pytest

from solvers import names
from solvers.log import Log
from test_interpolation import make_scene  # noqa: E402  (tests/solvers is on sys.path)

pytestmark = pytest.mark.usefixtures("private_function_cache")

LOW = 0.015     # m: the stated soles' error


@pytest.fixture(scope="module")
def walk():
    """The 15 fps procedural walk, keyframes 1, 8, 16 (toe.L rests over 3..10 with keyframe 8
    inside), stated soles 1.5 cm low."""
    _, capture, truth, kr = make_scene("walk", keyframes=3)
    extra = kr.actors[0].extra
    true_sole = dict(extra["sole_heights_m"])
    extra["sole_heights_m"] = {k: v - LOW for k, v in true_sole.items()}
    return capture, truth, kr, true_sole


def kr_with_soles(kr, sole):
    """A copy of the keyframe result ``kr`` stating other sole heights."""
    import copy
    out = copy.deepcopy(kr)
    out.actors[0].extra["sole_heights_m"] = dict(sole)
    return out


def _phase(prob, point, start):
    return next(ph for ph in prob.ground if ph.point == point and ph.start == start)


def test_held_key_poses_inside_a_phase_set_its_height(walk):
    from solvers.interpolation import problem as pr
    capture, truth, kr, true_sole = walk
    prob = pr.build_problem(capture, kr, "athlete", pr.Settings())
    assert prob.settings.key_poses == "hard"
    inside = _phase(prob, "toe.L", 3)
    assert 3 < 8 < inside.end
    z_key = truth.points[truth.index(8), names.POINT_INDEX["toe.L"], 2]
    assert inside.target[2] == pytest.approx(z_key, abs=1e-9)
    assert inside.target[2] == pytest.approx(true_sole["toe"], abs=1e-4)
    # a key pose on a phase's first or last frame (a foot landing or lifting) does not
    # count; such a phase, and the points no key pose holds inside a phase, rest at the
    # stated sole plus the offset the held ball showed (no heel is held inside a phase)
    edge = _phase(prob, "ankle.L", 1)
    assert edge.target is not None and edge.target[2] == pytest.approx(true_sole["ankle"], abs=1e-4)
    for point, kind in (("ankle.R", "ankle"), ("toe.R", "toe")):
        assert prob.sole_height(point) == pytest.approx(true_sole[kind], abs=1e-4)
    assert prob.sole == kr.actors[0].extra["sole_heights_m"]       # the stated soles are kept
    # and the user hears of it
    warned = [w for w in prob.warnings if "off their sole heights" in w]
    assert len(warned) == 1 and "toe.L 1.5 cm above" in warned[0] and "ankle.R 1.5 cm above" in warned[0]
    exact = pr.build_problem(capture, kr_with_soles(kr, true_sole), "athlete", pr.Settings())
    assert not [w for w in exact.warnings if "off their sole heights" in w]
    # refitted key poses move with the motion: the stated sole height stands
    refit = pr.build_problem(capture, kr, "athlete", pr.Settings(key_poses="refit"))
    assert _phase(refit, "toe.L", 3).target[2] == pytest.approx(true_sole["toe"] - LOW)


def test_rest_heights_fall_back_from_the_point_to_its_kind_to_all():
    from solvers.interpolation.problem import _rest_heights
    sole = {"ankle": 0.06, "toe": 0.02}
    assert _rest_heights({}, sole) == {"ankle.L": 0.06, "toe.L": 0.02, "ankle.R": 0.06, "toe.R": 0.02}
    r = _rest_heights({"toe.L": [0.03, 0.04], "ankle.R": []}, sole)
    assert r["toe.L"] == pytest.approx(0.035) and r["toe.R"] == pytest.approx(0.035)
    assert r["ankle.L"] == pytest.approx(0.075) and r["ankle.R"] == pytest.approx(0.075)
    r = _rest_heights({"toe.L": [0.03], "ankle.R": [0.05]}, sole)
    assert r["ankle.L"] == pytest.approx(0.05) and r["toe.R"] == pytest.approx(0.03)


def test_soft_ends_rise_from_where_the_phase_rests(walk):
    """A soft end's floor row and its gap x force term measure from the rest height."""
    from solvers.interpolation import problem as pr
    from solvers.interpolation.layout import Layout
    from solvers.interpolation.oracle import _ABOVE, Oracle
    capture, truth, kr, true_sole = walk
    prob = pr.build_problem(capture, kr, "athlete", pr.Settings(contact_soft_ends_s=0.1))
    j_toe = names.POINT_INDEX["toe.L"]
    checked = 0
    for j in range(prob.n_segments):
        seg = prob.segment(j)
        orc = Oracle(prob, seg, Layout(seg, prob.dt, prob.settings))
        f0 = int(seg.frames[0])
        for t, point in orc._soft_end_frames():
            if point != "toe.L" or not 3 <= f0 + t <= 10:
                continue
            rows = (orc.cr_kind == _ABOVE) & (orc.cr_t == t) & (orc.cr_j == j_toe)
            if rows.any():
                assert orc.sole_of_row[rows] == pytest.approx(true_sole["toe"], abs=1e-4)
                checked += 1
            gaps = (orc.compl_t == t) & (orc.compl_j == j_toe)
            assert orc.compl_h[gaps] == pytest.approx(true_sole["toe"], abs=1e-4)
    assert checked > 0


def test_the_solved_foot_stays_where_the_key_pose_puts_it(walk):
    """Solved, the resting ball holds the key pose's height through its phase instead of
    dropping to the stated sole between the keyframe and its neighbours."""
    from solvers.interpolation import problem as pr
    from solvers.interpolation.pipeline import interpolate
    capture, truth, kr, true_sole = walk
    a = interpolate(capture, kr, Log(), pr.Settings()).actors[0]
    assert a.converged, a.diagnostics["message"]
    from solvers.skeleton import forward_kinematics
    lengths = np.array([a.bone_lengths_m[b] for b in names.BONES])
    X = forward_kinematics(a.dof_values, lengths)
    frames = list(a.frames)
    P = X[[frames.index(f) for f in range(4, 10)], names.POINT_INDEX["toe.L"]]
    assert np.abs(P[:, 2] - true_sole["toe"]).max() < 1e-3, P[:, 2]
    # and it stays put (the old code held it 1.5 cm lower, between key poses that do not)
    assert np.linalg.norm(P[:, :2] - P[:, :2].mean(axis=0), axis=1).max() < 1e-3


def test_points_with_no_key_pose_inside_their_phases_rest_where_the_foot_pivots_at_their_ends():
    from solvers.interpolation import problem as pr
    _, capture, truth, kr = make_scene("walk", keyframes=2)
    keys = capture.actors[0].keyframes
    assert keys == [1, 16]
    true_sole = dict(kr.actors[0].extra["sole_heights_m"])
    prob0 = pr.build_problem(capture, kr, "athlete", pr.Settings())
    assert all(not pr._keys_in(keys, ph.start + 1, ph.end - 1) for ph in prob0.ground)   # none inside
    low = 0.006
    prob = pr.build_problem(capture, kr_with_soles(kr, {k: v - low for k, v in true_sole.items()}),
                            "athlete", pr.Settings())
    for point in names.FOOT_CONTACT_POINTS:
        kind = "ankle" if point.startswith("ankle") else "toe"
        assert prob.sole_height(point) == pytest.approx(true_sole[kind], abs=1e-4), point
    # the foot's lifted point on a phase's end does not count: at keyframe 1 the left foot
    # stands on its heel, its ball well up
    P1 = truth.points[truth.index(1)]
    assert P1[names.POINT_INDEX["toe.L"], 2] - true_sole["toe"] > 0.03
    assert pr._pivot_heights("toe.L", (1, 3), keys, P1[None], true_sole) == []
    assert pr._pivot_heights("ankle.L", (1, 6), keys, P1[None], true_sole) == [
        pytest.approx(P1[names.POINT_INDEX["ankle.L"], 2])]
    # nor a pivot further above its stated sole than PIVOT_REST_M: the stated soles stand
    far = pr.PIVOT_REST_M + 0.005
    stated = {k: v - far for k, v in true_sole.items()}
    prob = pr.build_problem(capture, kr_with_soles(kr, stated), "athlete", pr.Settings())
    assert prob.sole_height("ankle.L") == pytest.approx(stated["ankle"], abs=1e-9)
    # refitted key poses move with the motion: nothing pivots
    prob = pr.build_problem(capture, kr_with_soles(kr, {k: v - low for k, v in true_sole.items()}),
                            "athlete", pr.Settings(key_poses="refit"))
    assert prob.sole_height("ankle.L") == pytest.approx(true_sole["ankle"] - low, abs=1e-9)
