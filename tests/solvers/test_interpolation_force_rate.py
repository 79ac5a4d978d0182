"""The force-rate term's default (``Settings.force_rate_weight = None``): decided per
actor, on for one that never leaves the ground, off for one that flies; with it, a
lighter acceleration weight (``Settings.accel_weight = None``)."""

from dataclasses import replace

import numpy as np
import pytest

from solvers.log import Log
from test_interpolation import make_scene  # noqa: E402  (tests/solvers is on sys.path)

pytestmark = pytest.mark.usefixtures("private_function_cache")


@pytest.mark.parametrize("motion, given, decided", [
    ("walk", None, "grounded"), ("jump", None, 0.0),
    ("walk", 0.0, 0.0), ("jump", 15.0, 15.0), ("walk", 7, 7.0)])
def test_the_default_rate_is_on_only_for_an_actor_that_never_flies(motion, given, decided):
    from solvers.interpolation import problem as pr
    _, capture, truth, kr = make_scene(motion, keyframes=3)
    prob = pr.build_problem(capture, kr, "athlete", pr.Settings(force_rate_weight=given))
    assert bool(prob.flights) == (motion == "jump")
    expect = pr.GROUNDED_FORCE_RATE if decided == "grounded" else decided
    assert isinstance(prob.settings.force_rate_weight, float)
    assert prob.settings.force_rate_weight == expect


@pytest.mark.parametrize("motion, rate, accel, decided", [
    ("walk", None, None, "grounded"), ("jump", None, None, "flying"),
    ("walk", 0.0, None, "flying"), ("jump", 15.0, None, "flying"), ("walk", None, 500, 500.0)])
def test_the_default_acceleration_weight_is_lighter_where_the_rate_smooths(motion, rate, accel, decided):
    from solvers.interpolation import problem as pr
    _, capture, truth, kr = make_scene(motion, keyframes=3)
    prob = pr.build_problem(capture, kr, "athlete", pr.Settings(force_rate_weight=rate, accel_weight=accel))
    expect = {"grounded": pr.GROUNDED_ACCEL_WEIGHT, "flying": pr.ACCEL_WEIGHT}.get(decided, decided)
    assert prob.settings.accel_weight == expect


def test_settings_accept_none_and_refuse_a_bad_rate():
    from solvers.interpolation.problem import Settings
    Settings(force_rate_weight=None, accel_weight=None).validate()
    for bad in (-1.0, float("inf"), "3"):
        with pytest.raises(ValueError, match="settings.force_rate_weight"):
            Settings(force_rate_weight=bad).validate()
        with pytest.raises(ValueError, match="settings.accel_weight"):
            Settings(accel_weight=bad).validate()


def _vertical_bw(actor):
    fz = np.zeros(len(actor.frames))
    for cf in actor.contact_forces:
        fz[np.asarray(cf.frames) - actor.frames[0]] += np.asarray(cf.force)[:, 2]
    return fz / (actor.mass_kg * 9.81)


def test_a_walk_by_default_gets_a_smoother_ground_force_and_says_so():
    """The procedural walk (15 fps): measured, the largest frame-to-frame change of the
    total vertical force 0.62 body weight with the rate off, 0.42 by default."""
    from solvers.interpolation import problem as pr
    from solvers.interpolation.pipeline import interpolate
    _, capture, truth, kr = make_scene("walk", keyframes=3)
    log_off, log_on = Log(), Log()
    off = interpolate(capture, kr, log_off, pr.Settings(force_rate_weight=0.0)).actors[0]
    on = interpolate(capture, kr, log_on, pr.Settings()).actors[0]
    # the log says so when it was decided, not when it was asked for
    assert any("never leaves the ground" in t for _, t in log_on.messages)
    assert not any("never leaves the ground" in t for _, t in log_off.messages)
    assert off.converged and on.converged
    assert {s["force_rate_weight"] for s in on.diagnostics["segments"]} == {pr.GROUNDED_FORCE_RATE}
    assert {s["force_rate_weight"] for s in off.diagnostics["segments"]} == {0.0}
    jump_off = np.abs(np.diff(_vertical_bw(off))).max()
    jump_on = np.abs(np.diff(_vertical_bw(on))).max()
    assert jump_on < 0.8 * jump_off, (jump_on, jump_off)
    # the rate does not buy smoothness with the images: same fit within half a pixel
    assert on.diagnostics["reprojection_px_mean"] < off.diagnostics["reprojection_px_mean"] + 0.5


def test_a_segment_end_is_drawn_to_the_force_at_its_keyframe():
    """``Segment.end_forces``: rows after the frame pairs, ``A x - b`` the end frame's total
    force less the target, weighted ``END_FORCE_WEIGHT`` x a frame pair."""
    from solvers.interpolation import framemodel
    from solvers.interpolation import problem as pr
    from solvers.interpolation.layout import Layout
    from solvers.interpolation.oracle import END_FORCE_WEIGHT, Oracle
    _, capture, truth, kr = make_scene("walk", keyframes=3)
    prob = pr.build_problem(capture, kr, "athlete")
    k = int(prob.key_frames[1])
    target = np.array([0.1, -0.05, 0.9])
    prob = replace(prob, key_forces={k: target})
    seg0, seg1 = prob.segment(0), prob.segment(1)
    assert seg0.end_forces[0] is None and seg0.end_forces[1] is target
    assert seg1.end_forces[0] is target and seg1.end_forces[1] is None
    lay = Layout(seg1, prob.dt, prob.settings)
    orc = Oracle(prob, seg1, lay)
    m = 3 * (seg1.n - 1)
    # then each foot's rows (Settings.foot_force_rate_share), two feet a frame pair
    assert orc.rate_A.shape[0] == m + 3 + 6 * (seg1.n - 1)
    x = np.zeros(lay.nx)
    D = framemodel.friction_basis(prob.settings.mu)
    beta = np.random.default_rng(0).uniform(0.0, 0.3, framemodel.N_BASIS)
    F = np.zeros(3)
    for j in range(framemodel.N_APPLY):
        if lay.beta_idx[0, j, 0] >= 0:
            x[lay.beta_idx[0, j]] = beta
            F += D @ beta
    r = orc.rate_A @ x - orc.rate_b
    np.testing.assert_allclose(r[m:m + 3], F - target, atol=1e-12)
    w = orc.rate_W.diagonal()
    assert w[m] == pytest.approx(END_FORCE_WEIGHT * w[0]) and w[0] > 0


def test_refit_joins_the_segments_forces_at_the_keyframes():
    """Refit's held pass draws each segment's end to the first pass's mean force there;
    measured on this 2 px walk: steps of 0.08 and 0.32 body weight at the two interior
    keyframes without, 0.006 and 0.02 with."""
    from solvers.interpolation import problem as pr
    from solvers.interpolation import refit
    _, capture, truth, kr = make_scene("walk", keyframes=4, noise=2.0)
    prob = pr.build_problem(capture, kr, "athlete", pr.Settings(key_poses="refit", workers=1))
    held, sols = refit.solve_refit(prob, capture.actor("athlete"), Log())
    assert set(held.key_forces) == {int(f) for f in prob.key_frames[1:-1]}
    assert all(s.status == "converged" for s in sols)
    mg = prob.mass_kg * 9.81
    for a, b in zip(sols[:-1], sols[1:]):
        step = np.linalg.norm(a.forces[-1].sum(0) - b.forces[0].sum(0)) / mg
        assert step < 0.15, (int(a.frames[-1]), step)
    # flying actors get no force rate, hence no targets
    _, capture, truth, kr = make_scene("jump", keyframes=4, noise=2.0)
    prob = pr.build_problem(capture, kr, "athlete", pr.Settings(key_poses="refit", workers=1))
    held, _ = refit.solve_refit(prob, capture.actor("athlete"), Log())
    assert held.key_forces == {}


def test_a_walk_re_solve_keeps_the_actors_rate():
    """A drag re-solve of a walk's middle segment is solved with the actor's rate (the
    span alone has no flight either way: the rate is decided on the whole clip), its ends
    drawn to the previous result's forces at the two keyframes."""
    import copy
    from solvers.formats import parse_capture
    from solvers.interpolation import problem as pr
    from solvers.interpolation.pipeline import interpolate
    doc, capture, truth, kr = make_scene("walk", keyframes=4)
    prev = interpolate(capture, kr, Log())
    keys = sorted(doc["actors"][0]["keyframes"])
    lo, hi = keys[1], keys[2]
    frame = (lo + hi) // 2
    dragged = copy.deepcopy(doc)
    obs = dragged["actors"][0]["observations"]
    o = next(o for o in obs if o["frame"] == frame and o["point"] == "knee.L")
    obs.append(dict(o, uv=[o["uv"][0] + 15.0, o["uv"][1]], source="drag"))
    new = interpolate(parse_capture(dragged), None, Log(), warm_start=prev, frames=(frame, frame)).actors[0]
    assert new.converged, new.diagnostics["message"]
    seg = next(s for s in new.diagnostics["segments"] if s["frames"] == [lo, hi])
    assert seg["force_rate_weight"] == pr.GROUNDED_FORCE_RATE
    from solvers.interpolation.resolve import _forces_at
    F = _forces_at(prev.actors[0], [lo])[lo]
    assert F[2] == pytest.approx(_vertical_bw(prev.actors[0])[lo - int(prev.actors[0].frames[0])])


def _foot_vertical_bw(actor, side):
    fz = np.zeros(len(actor.frames))
    for cf in actor.contact_forces:
        if cf.point.endswith("." + side):
            fz[np.asarray(cf.frames) - actor.frames[0]] += np.asarray(cf.force)[:, 2]
    return fz / (actor.mass_kg * 9.81)


def test_each_foot_s_own_rate_smooths_the_hand_over_between_the_feet():
    """``foot_force_rate_share``: with the total's rate alone the load may jump from one
    foot to the other; each foot's own rate beside it makes the feet's forces change
    more slowly while the total still carries the body (the root rows hold). Measured on
    the procedural walk: each foot's mean frame-to-frame change 0.171 -> 0.124 body weight."""
    from solvers.interpolation import problem as pr
    from solvers.interpolation.pipeline import interpolate
    _, capture, truth, kr = make_scene("walk", keyframes=3)
    total_only = interpolate(capture, kr, Log(), pr.Settings(foot_force_rate_share=0.0)).actors[0]
    feet = interpolate(capture, kr, Log(), pr.Settings()).actors[0]
    assert total_only.converged and feet.converged
    steps = {}
    for name, actor in (("total_only", total_only), ("feet", feet)):
        steps[name] = np.mean([np.abs(np.diff(_foot_vertical_bw(actor, s))).mean() for s in "LR"])
    assert steps["feet"] < 0.9 * steps["total_only"], steps
    assert feet.diagnostics["root_residual_force_N_max"] < 1.0
    with pytest.raises(ValueError, match="settings.foot_force_rate_share"):
        pr.Settings(foot_force_rate_share=-0.1).validate()
