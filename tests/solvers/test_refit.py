"""Refitted key poses (``Settings.key_poses = "refit"``, ``solvers/interpolation/refit.py``)
and the ``auto`` choice between refit and held key poses.

The scene is the procedural jump of ``test_interpolation`` (15 fps, static camera, 1 px
tracking noise, true key poses); a key pose is spoiled on purpose along the camera ray,
as a monocular keyframe stage spoils it.
"""

import copy

import numpy as np
import pytest

from solvers.errors import SolveError
from solvers.log import Log

from test_interpolation import G, make_scene, solve  # noqa: E402  (tests/solvers is on sys.path)
from test_interpolation_soft_keys import _depth_direction, _displace_key  # noqa: E402

pytestmark = pytest.mark.usefixtures("private_function_cache")

SIGMA = {"depth_m": 0.03, "lateral_px": 1.0, "angle_rad": 0.03}


def _with_sigma(kr, sigma=SIGMA):
    kr = copy.deepcopy(kr)
    kr.actors[0].extra["key_pose_sigma"] = copy.deepcopy(sigma)
    return kr


def test_auto_holds_exact_key_poses_and_refits_uncertain_ones():
    from solvers.interpolation import problem as pr
    _, capture, truth, kr = make_scene(keyframes=4)
    assert pr.Settings().key_poses == "auto"
    exact = pr.build_problem(capture, kr, "athlete")
    assert exact.settings.key_poses == "hard"
    sigma = {"depth_m": 0.05, "lateral_px": 2.0, "angle_rad": 0.04}
    loose = pr.build_problem(capture, _with_sigma(kr, sigma), "athlete")
    s = loose.settings
    assert (s.key_poses, s.key_depth_sigma_m, s.key_lateral_px, s.key_angle_sigma_rad) == \
        ("refit", 0.05, 2.0, 0.04)
    assert loose.n_segments == exact.n_segments == 3           # refit keeps the segments apart
    assert not loose.segment(0).soft_keys
    # an explicit mode is kept; the widths are still the keyframe stage's
    held = pr.build_problem(capture, _with_sigma(kr, sigma), "athlete", pr.Settings(key_poses="hard"))
    assert held.settings.key_poses == "hard" and held.settings.key_depth_sigma_m == 0.05


@pytest.mark.parametrize("bad", [{"depth_m": 0.03, "lateral_px": 1.0},
                                 {"depth_m": 0.0, "lateral_px": 1.0, "angle_rad": 0.03},
                                 {"depth_m": "far", "lateral_px": 1.0, "angle_rad": 0.03},
                                 [0.03, 1.0, 0.03]])
def test_bad_key_pose_sigma_is_refused_by_name(bad):
    from solvers.interpolation import problem as pr
    _, capture, truth, kr = make_scene(keyframes=4)
    with pytest.raises(SolveError, match="key_pose_sigma"):
        pr.build_problem(capture, _with_sigma(kr, bad), "athlete")


def test_keyframe_stage_states_its_key_poses_uncertainty_unless_points_are_exact():
    from solvers.keyframes.pipeline import KEY_POSE_SIGMA_AT_2PX, key_pose_sigma
    assert key_pose_sigma(2.0) == KEY_POSE_SIGMA_AT_2PX
    assert key_pose_sigma(1.0)["depth_m"] == pytest.approx(0.5 * KEY_POSE_SIGMA_AT_2PX["depth_m"])
    assert key_pose_sigma(0.0) is None


def test_keyframe_result_carries_key_pose_sigma_to_the_interpolation(tmp_path):
    """The keyframe stage's result written and read back: the field survives, so a
    result saved between the stages is refitted as well."""
    from solvers import stages
    from solvers.formats import load_result, parse_capture, save_result
    from solvers.interpolation import problem as pr
    doc, capture, truth, _ = make_scene(keyframes=4)
    for sigma_px, expected in ((2.0, "refit"), (0.0, "hard")):
        d = copy.deepcopy(doc)
        d["actors"][0]["annotation_sigma_px"] = sigma_px
        cap = parse_capture(d)
        kr = stages.get_stage("keyframes")(cap, Log())
        save_result(tmp_path / "kr.json", kr)
        back = load_result(tmp_path / "kr.json")
        assert ("key_pose_sigma" in back.actors[0].extra) == (sigma_px > 0)
        assert pr.build_problem(cap, back, "athlete").settings.key_poses == expected


def test_consensus_is_the_mean_of_the_segments_that_reached_a_keyframe():
    from solvers.interpolation import problem as pr
    from solvers.interpolation.refit import consensus_key_poses
    from solvers.interpolation.transcription import SegmentSolution
    _, capture, truth, kr = make_scene(keyframes=4)
    prob = pr.build_problem(capture, kr, "athlete")
    sols = []
    for i in range(prob.n_segments):
        a, b = prob.segment_frames(i)
        q = np.tile(prob.key_q[0], (b - a + 1, 1))
        q[:, 0] = float(i)               # each segment puts root.tx at its index
        sols.append(SegmentSolution(frames=np.arange(a, b + 1), q=q,
                                    status="failed" if i == 2 else "converged"))
    key_q, votes = consensus_key_poses(prob, sols)
    assert votes.tolist() == [1, 2, 1, 0]
    assert key_q[:3, 0].tolist() == [0.0, 0.5, 1.0]
    assert np.array_equal(key_q[3], prob.key_q[3])                # nobody reached it: as estimated
    assert np.array_equal(key_q[1, 1:], prob.key_q[0, 1:])


def test_new_key_poses_move_the_contacts_they_fix():
    from solvers.interpolation import problem as pr
    _, capture, truth, kr = make_scene(keyframes=4)
    prob = pr.build_problem(capture, kr, "athlete")
    shifted = prob.key_q.copy()
    shifted[:, 0] += 0.01
    moved = pr.with_key_poses(prob, capture.actors[0], shifted)
    held = [(a, b) for a, b in zip(prob.ground, moved.ground) if a.target is not None]
    assert held and all(np.allclose(b.target - a.target, [0.01, 0.0, 0.0]) for a, b in held)
    lifted = prob.key_q.copy()
    lifted[:, 2] += 0.2                                             # every foot 20 cm up
    with pytest.raises(pr.ProblemError) as e:
        pr.with_key_poses(prob, capture.actors[0], lifted)
    assert e.value.status == "contact_off_floor"
    with pytest.raises(ValueError, match="key_q"):
        pr.with_key_poses(prob, capture.actors[0], shifted[:-1])


def test_key_pose_displaced_in_depth_is_refitted_and_held():
    """The interior key pose's root moved 5 cm along the camera ray: refit puts it back near
    the motion the tracks and physics imply and holds it there (both segments meet at it);
    the feet no longer sink into the floor to reach it."""
    from solvers.interpolation import problem as pr
    _, capture, truth, kr = make_scene(keyframes=4)
    k = int(capture.actors[0].keyframes[1])
    root = truth.q[k - 1, :3]
    d = _depth_direction(capture, kr, k, root)
    bad = _with_sigma(_displace_key(kr, k, 0.05 * d))
    refit, log = solve(capture, bad)                               # auto: the result has key_pose_sigma
    hard, _ = solve(capture, bad, key_poses="hard")
    a, h = refit.actors[0], hard.actors[0]
    assert a.converged, a.diagnostics["message"]
    i = k - int(a.frames[0])
    err_refit = np.linalg.norm(a.dof_values[i, :3] - root)
    err_hard = np.linalg.norm(h.dof_values[i, :3] - root)
    assert err_hard == pytest.approx(0.05, abs=1e-6)
    assert err_refit < 0.5 * err_hard
    dg, dh = a.diagnostics, h.diagnostics
    assert len(dg["segments"]) == 3
    assert all(s["refit"]["votes"] >= 1 for s in dg["segments"])
    assert dg["root_residual_force_N_max"] < 0.005 * a.mass_kg * G
    assert dg["ground_penetration_mm_max"] < min(1.0, 0.5 * dh["ground_penetration_mm_max"])
    assert dg["contact_slide_mm_mean"] < dh["contact_slide_mm_mean"]
    # the motion passes through the refitted key poses, which differ from the estimates
    prob = pr.build_problem(capture, bad, "athlete")
    keys = np.array(capture.actors[0].keyframes) - int(a.frames[0])
    assert not np.allclose(a.dof_values[keys], prob.key_q)


def test_refit_that_contradicts_a_contact_holds_the_estimates_with_a_warning(monkeypatch):
    from solvers.interpolation import refit
    from solvers.interpolation.problem import ProblemError
    _, capture, truth, kr = make_scene(keyframes=4)

    def contradict(prob, actor, key_q):
        raise ProblemError("contact_moves", "ground contact toe.L frames 1..4: 6 cm apart")

    monkeypatch.setattr(refit, "with_key_poses", contradict)
    result, log = solve(capture, _with_sigma(kr))
    a = result.actors[0]
    assert a.converged
    assert any("held as estimated" in t for lv, t in log.messages if lv == "WARNING")
    keys = np.array(capture.actors[0].keyframes)
    i = keys - int(a.frames[0])
    assert np.allclose(a.dof_values[i], kr.actors[0].dof_values)    # the estimates, held


@pytest.mark.parametrize("after", [1, 4])
def test_cancel_stops_either_pass(after):
    """Cancelled after the first segment of step 1 or during step 3: the stage stops
    (no result), as a held solve does."""
    import threading
    from solvers.interpolation.pipeline import interpolate
    from solvers.log import Cancelled
    _, capture, truth, kr = make_scene(keyframes=4)
    stop = threading.Event()
    seen = []

    def progress(fraction, text=""):
        if text.startswith("segment"):
            seen.append(text)
            if len(seen) >= after:
                stop.set()

    with pytest.raises(Cancelled):
        interpolate(capture, _with_sigma(kr), Log(progress=progress, cancel=stop))
    assert len(seen) >= after
    if after > 3:                                          # step 1 has three segments
        assert any("refitted" in t for t in seen)


def test_a_footprint_takes_its_places_from_one_program():
    """Heel and ball of one foot overlapping in time get their places from the same
    segment (the one holding most of their frames), so they fit one rigid foot."""
    from solvers.interpolation import problem as pr
    from solvers.interpolation.refit import solved_places
    from solvers.interpolation.transcription import SegmentSolution
    _, capture, truth, kr = make_scene(keyframes=4)
    prob = pr.build_problem(capture, kr, "athlete")
    sols = []
    for i in range(prob.n_segments):
        a, b = prob.segment_frames(i)
        inside = [ph for ph in prob.ground if max(ph.start, a) <= min(ph.end, b)]
        places = [np.array([float(i), 0.0, 0.0]) for _ in inside]      # x = the segment's index
        sols.append(SegmentSolution(frames=np.arange(a, b + 1), status="converged",
                                    targets=(places, [], [])))
    places = solved_places(prob, sols)
    assert set(places) == {("ground", i) for i in range(len(prob.ground))}
    for i, ph in enumerate(prob.ground):
        partners = [h for h, other in enumerate(prob.ground) if other.point[-2:] == ph.point[-2:]
                    and max(other.start, ph.start) <= min(other.end, ph.end)]
        assert all(places[("ground", h)][0] == places[("ground", i)][0] for h in partners)
    # a failed segment gives no place
    sols[0].status = "failed"
    assert all(v[0] != 0.0 for v in solved_places(prob, sols).values())


def test_planted_clip_ends_take_the_estimate_as_a_second_vote():
    """At the clip's first and last keyframe, with a contact at its frame and one segment's
    vote, the key pose is the mean of the estimate and that vote and every place of the
    footprint moves by half the way to the estimate's foot, along the floor; interior key
    poses and a keyframe no segment reached stay as they were."""
    from solvers import names
    from solvers.interpolation import problem as pr
    from solvers.interpolation.refit import _footprints, with_planted_ends
    from solvers.skeleton import forward_kinematics
    _, capture, truth, kr = make_scene(keyframes=4)
    prob = pr.build_problem(capture, kr, "athlete")
    K = len(prob.key_frames)
    ends = [k for k in (0, K - 1)
            if any(ph.start <= prob.key_frames[k] <= ph.end for ph in prob.ground)]
    assert ends, "the scene should start or end standing"
    consensus = prob.key_q.copy()
    consensus[:, 0] += 0.04                       # every segment put the body 4 cm along x
    places = {("ground", i): np.array([0.1 * i, 0.2, 0.03]) for i in range(len(prob.ground))}
    votes = np.array([1] + [2] * (K - 2) + [1])
    key_q, moved, planted = with_planted_ends(prob, consensus, votes, places)
    assert planted == ends
    for k in range(K):
        want = 0.5 * (prob.key_q[k] + consensus[k]) if k in ends else consensus[k]
        assert np.allclose(key_q[k], want), k
    touched = set()
    for k in ends:
        f = prob.key_frames[k]
        X = forward_kinematics(prob.key_q[k], prob.lengths)
        for group in _footprints(prob):
            at_f = [i for kind, i in group if kind == "ground" and prob.ground[i].start <= f <= prob.ground[i].end]
            if not at_f:
                continue
            i = min(at_f)                      # the footprint moves with its first phase at f
            own = X[names.POINT_INDEX[prob.ground[i].point]]
            shift = moved[("ground", i)] - places[("ground", i)]
            assert np.allclose(shift[:2], 0.5 * (own[:2] - places[("ground", i)][:2]))
            assert shift[2] == 0.0                            # on its sole's height still
            for key in group:                                  # one rigid foot
                assert np.allclose(moved[key] - places[key], shift)
            touched |= set(group)
    assert touched and all(np.array_equal(moved[key], places[key]) for key in set(places) - touched)
    # no segment reached the last keyframe: nothing to average it with
    votes[-1] = 0
    key_q, _, planted = with_planted_ends(prob, consensus, votes, places)
    assert K - 1 not in planted and np.array_equal(key_q[-1], consensus[-1])


def test_feet_stay_put_with_the_keyframe_stage_key_poses():
    """The whole default path (keyframe stage, then refit): the contacts do not slide and
    the soles do not sink, where the mean of two segments' key poses alone slid 1 mm on
    this jump and 3-6 mm with the place of each phase from a different segment."""
    from solvers import stages
    for motion in ("jump", "walk"):
        doc, capture, truth, _ = make_scene(motion=motion, keyframes=4)
        kr = stages.get_stage("keyframes")(capture, Log())
        result, _ = solve(capture, kr)
        d = result.actors[0].diagnostics
        assert result.actors[0].converged, d["message"]
        assert d["contact_slide_mm_mean"] < 0.5, motion
        assert d["ground_penetration_mm_max"] < 1.0, motion


def test_step_1_solves_a_poorly_reprojecting_segment_again_from_the_images_start(monkeypatch):
    """Step 1 stops at its iteration cap by design, so a segment there counts as done:
    where it reprojects poorly it is solved again from the propagated start and the lower
    objective is kept, whichever start reached it.  At the default factor this jump's
    middle segment (6.8 px after step 1) is retried; then every segment is made "poor"
    (``RESOLVE_PX_FACTOR`` 0)."""
    from dataclasses import replace
    from solvers.interpolation import init, problem as pr, refit
    from solvers.interpolation.solve import solve_segments
    _, capture, truth, kr = make_scene(keyframes=4)
    prob = pr.build_problem(capture, _with_sigma(kr), "athlete")
    loose = replace(prob, soft_segments=True, settings=refit.first_pass_settings(prob.settings))
    plain = init.solve_auto(loose, Log(), True, solve_segments, capped=True)
    limit = init.RESOLVE_PX_FACTOR * loose.settings.noise_px
    retried = [("start" in s.stats) for s in plain]
    assert retried == [init._reprojection_px(loose, s) > limit for s in plain] and any(retried)
    monkeypatch.setattr(init, "RESOLVE_PX_FACTOR", 0.0)
    retried = init.solve_auto(loose, Log(), True, solve_segments, capped=True)
    for s in retried:
        st = s.stats["start"]
        assert s.status in refit.VOTING
        objective = {k: st[k]["objective"] for k in ("linear", "propagated")}
        margin = loose.settings.objective_tol * abs(objective["linear"])
        assert objective[st["kept"]] <= min(objective.values()) + margin
        assert s.stats["objective"] == pytest.approx(objective[st["kept"]])
    # a step-1 segment is not converged at its cap: the rule without ``capped`` would never
    # keep the other start for it
    assert any(s.status == "not_converged" for s in retried)
    # end to end: each segment's diagnostics name its step-1 start
    result, _ = solve(capture, _with_sigma(kr))
    assert {s["refit"]["first_pass"]["start"] for s in result.actors[0].diagnostics["segments"]} <= \
        {"linear", "propagated"}


def test_velocity_continuity_asked_for_holds_after_the_refit():
    """``continuity="velocity"`` holds in the result whatever path made it: refit's held
    pass and the loosening re-solve segments with free end velocities, and a last pass
    (``solve.velocity_pass``) makes them continuous again at every interior keyframe."""
    _, capture, truth, kr = make_scene(keyframes=4)
    est = _with_sigma(kr)
    free, _ = solve(capture, est, continuity="position")
    held, log = solve(capture, est, continuity="velocity")
    f, h = free.actors[0], held.actors[0]
    assert h.converged, h.diagnostics["message"]
    assert f.diagnostics["velocity_jump_at_keyframes_max"] > 0.1          # rad/s or m/s
    assert h.diagnostics["velocity_jump_at_keyframes_max"] < 1e-6
    assert h.diagnostics["velocity_pass"]["reason"] == "continuity"
    assert "velocity_pass" not in f.diagnostics
    assert all("refit" in s for s in h.diagnostics["segments"])
    assert h.diagnostics["root_residual_force_N_max"] < 0.005 * h.mass_kg * G
