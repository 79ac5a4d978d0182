"""The force-rate term's default (``Settings.force_rate_weight = None``): decided per
actor, on for one that never leaves the ground, off for one that flies."""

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


def test_settings_accept_none_and_refuse_a_bad_rate():
    from solvers.interpolation.problem import Settings
    Settings(force_rate_weight=None).validate()
    for bad in (-1.0, float("inf"), "3"):
        with pytest.raises(ValueError, match="settings.force_rate_weight"):
            Settings(force_rate_weight=bad).validate()


def _vertical_bw(actor):
    fz = np.zeros(len(actor.frames))
    for cf in actor.contact_forces:
        fz[np.asarray(cf.frames) - actor.frames[0]] += np.asarray(cf.force)[:, 2]
    return fz / (actor.mass_kg * 9.81)


def test_a_walk_by_default_gets_a_smoother_ground_force_and_says_so():
    """The procedural walk (15 fps): measured, the largest frame-to-frame change of the
    total vertical force 0.62 body weight with the rate off, 0.37 by default."""
    from solvers.interpolation import problem as pr
    from solvers.interpolation.pipeline import interpolate
    _, capture, truth, kr = make_scene("walk", keyframes=3)
    off = interpolate(capture, kr, Log(), pr.Settings(force_rate_weight=0.0)).actors[0]
    on = interpolate(capture, kr, Log(), pr.Settings()).actors[0]
    assert off.converged and on.converged
    assert {s["force_rate_weight"] for s in on.diagnostics["segments"]} == {pr.GROUNDED_FORCE_RATE}
    assert {s["force_rate_weight"] for s in off.diagnostics["segments"]} == {0.0}
    jump_off = np.abs(np.diff(_vertical_bw(off))).max()
    jump_on = np.abs(np.diff(_vertical_bw(on))).max()
    assert jump_on < 0.75 * jump_off, (jump_on, jump_off)
    # the rate does not buy smoothness with the images: same fit within half a pixel
    assert on.diagnostics["reprojection_px_mean"] < off.diagnostics["reprojection_px_mean"] + 0.5
