"""Soft contact ends (``Settings.contact_soft_ends_s``): a labelled weight transfer whose
first or last frames may find the foot point above the floor, where it cannot push."""

import numpy as np
import pytest

from solvers import names
from solvers.log import Log
from test_interpolation import make_scene  # noqa: E402  (tests/solvers is on sys.path)

pytestmark = pytest.mark.usefixtures("private_function_cache")

SOFT = 0.1          # s: two frames at the scenes' 15 fps


def scene(motion="walk", keyframes=3, seed=0):
    """test_interpolation's scenes (15 fps, 1 px tracks, true key poses): capture, truth, keys."""
    _, capture, truth, kr = make_scene(motion, keyframes=keyframes, seed=seed)
    return capture, truth, kr


def oracle(prob, j):
    from solvers.interpolation.layout import Layout
    from solvers.interpolation.oracle import Oracle
    seg = prob.segment(j)
    lay = Layout(seg, prob.dt, prob.settings)
    return seg, lay, Oracle(prob, seg, lay)


@pytest.mark.parametrize("motion", ["walk", "jump"])
def test_only_weight_transfers_get_soft_ends(motion):
    """A walk hands its weight from foot to foot and heel to ball; a jump's heels lift
    before the balls do (soft), but the take-off and landing frames stay held."""
    from solvers.interpolation import problem as pr
    from solvers.interpolation.oracle import _ABOVE, _HEIGHT
    capture, truth, kr = scene(motion, keyframes=3 if motion == "walk" else 4)
    prob = pr.build_problem(capture, kr, "athlete", pr.Settings(contact_soft_ends_s=SOFT))
    on = prob.touching()
    k = int(np.ceil(SOFT / prob.dt - 1e-9))
    found = 0
    for j in range(prob.n_segments):
        seg, lay, orc = oracle(prob, j)
        soft = orc._soft_end_frames()
        found += len(soft)
        f0 = int(seg.frames[0])
        for t, point in soft:
            f = f0 + t
            ph = next(p for p in prob.ground if p.point == point and p.start <= f <= p.end)
            near_start = f < ph.start + k and ph.start > prob.frames[0] and on[prob.index(ph.start) - 1]
            near_end = f > ph.end - k and ph.end < prob.frames[-1] and on[prob.index(ph.end) + 1]
            assert near_start or near_end, (f, ph)
        # each soft frame: a floor row and a gap x force term, no height row
        kinds = {(int(t), int(jp), int(kd)) for t, jp, kd in zip(orc.cr_t, orc.cr_j, orc.cr_kind)}
        terms = set(zip(orc.compl_t.tolist(), orc.compl_j.tolist()))
        for t, point in soft:
            if not 0 < t < seg.n - 1:
                continue
            jp = names.POINT_INDEX[point]
            assert (t, jp, _ABOVE) in kinds and (t, jp) in terms
            assert (t, jp, _HEIGHT) not in kinds
    assert found > 0
    flight = [i for i in range(1, len(on)) if on[i - 1] and not on[i]]
    if motion == "jump":
        assert flight                                  # and its last contact frames are held:
        for j in range(prob.n_segments):
            seg, lay, orc = oracle(prob, j)
            for t, point in orc._soft_end_frames():
                assert prob.index(int(seg.frames[t])) + 1 not in flight


def test_soft_end_term_has_an_exact_gradient():
    from solvers.interpolation import problem as pr
    from solvers.interpolation.layout import initial_guess
    from solvers.interpolation.transcription import initial_forces
    capture, truth, kr = scene()
    prob = pr.build_problem(capture, kr, "athlete", pr.Settings(contact_soft_ends_s=SOFT))
    j = next(j for j in range(prob.n_segments) if len(oracle(prob, j)[2].compl_t))
    seg, lay, orc = oracle(prob, j)
    x = initial_guess(prob, seg, lay)
    initial_forces(orc, x)
    x = x + np.random.default_rng(0).normal(size=x.size) * 1e-3
    x[lay.n_ctrl:lay.n_ctrl + lay.n_force] = np.abs(x[lay.n_ctrl:lay.n_ctrl + lay.n_force]) + 0.01
    c = orc.evaluate(x)
    assert orc._compl_value(x, c) != 0.0
    _, grad = orc.grad_f(x)
    beta = np.unique(np.concatenate(orc.compl_beta))
    # controls that move a soft point: the window of its frame
    t0 = int(orc.compl_t[0])
    ctrl = lay.win_x[t0][(lay.win_x[t0] >= 0) & (lay.win_x[t0] < lay.n_ctrl)]
    rng = np.random.default_rng(1)
    cols = np.concatenate([beta[:8], rng.choice(ctrl, 10, replace=False)])
    eps = 1e-6
    for i in cols:
        e = np.zeros_like(x)
        e[i] = eps
        fd = (orc.f(x + e) - orc.f(x - e)) / (2 * eps)
        assert fd == pytest.approx(grad[i], rel=1e-5, abs=1e-5), i


def test_soft_ends_are_on_by_default_and_can_be_turned_off():
    from solvers.interpolation.problem import SOFT_ENDS_S, Settings
    assert Settings().soft_ends_s() == SOFT_ENDS_S > 0
    assert Settings(contact_soft_ends_s=None).soft_ends_s() == SOFT_ENDS_S
    assert Settings(force_rate_weight=15.0, contact_soft_ends_s=0).soft_ends_s() == 0.0
    assert Settings(contact_soft_ends_s=0.05).soft_ends_s() == 0.05
    for bad in (-0.1, float("inf"), "0.1"):
        with pytest.raises(ValueError, match="settings.contact_soft_ends_s"):
            Settings(contact_soft_ends_s=bad).validate()


def test_refit_first_pass_holds_every_contact_frame():
    """Soft ends in refit's first pass sent a walk to a wrong basin (measured): only the
    held pass has them."""
    from solvers.interpolation import problem as pr
    from solvers.interpolation.refit import first_pass_settings
    s = pr.Settings(contact_soft_ends_s=0.05, force_rate_weight=3.0)
    first = first_pass_settings(s)
    assert first.contact_soft_ends_s == 0.0 and s.contact_soft_ends_s == 0.05
    assert first.force_rate_weight == 3.0 and first.continuity == "position"


def test_a_soft_end_never_pushes_from_above_the_floor():
    """Soft ends alone (no force rate): at this scene's 15 fps two soft frames cover the
    whole of a double support, and a force rate there trades the push-from-above penalty
    against a smooth total force (measured: toe.L 27 mm up pushing 0.11 body weight)."""
    from solvers.interpolation import problem as pr
    from solvers.interpolation.pipeline import interpolate
    capture, truth, kr = scene()
    result = interpolate(capture, kr, Log(), pr.Settings(contact_soft_ends_s=SOFT, force_rate_weight=0.0))
    a = result.actors[0]
    assert a.converged, a.diagnostics["message"]
    held = interpolate(capture, kr, Log(), pr.Settings(contact_soft_ends_s=0.0, force_rate_weight=0.0)).actors[0]
    # the points keep their places (the held solve of this 15 fps walk slides 3.5 mm)
    assert a.diagnostics["contact_slide_mm_mean"] <= held.diagnostics["contact_slide_mm_mean"] + 0.2
    assert a.diagnostics["ground_penetration_mm_max"] < 0.5
    prob = pr.build_problem(capture, kr, "athlete", pr.Settings(contact_soft_ends_s=SOFT, force_rate_weight=0.0))
    mg = a.mass_kg * 9.81
    checked = 0
    for j in range(prob.n_segments):
        seg, lay, orc = oracle(prob, j)
        for t, point in orc._soft_end_frames():
            if not 0 < t < seg.n - 1:
                continue
            f = int(seg.frames[t])
            i = f - int(a.frames[0])
            gap = a.joints_world[i, names.POINT_INDEX[point], 2] - prob.sole_height(point)
            cf = next(c for c in a.contact_forces if c.point == point)
            fz = float(cf.force[list(cf.frames).index(f), 2]) / mg
            assert gap > -2e-4
            # it pushes only on the floor (within 3 mm for a body weight, what a sole compresses;
            # the penalty's weight sets the tolerance)
            assert gap * fz <= 3.0 / orc.w_compl, (f, point, gap, fz)
            checked += 1
    assert checked > 0
