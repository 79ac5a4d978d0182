"""The force weight's default (``Settings.force_weight = None``): decided per actor,
heavy for one that flies (its stance forces spread instead of one-frame spikes), light
for one that never does; with it the soft contact ends' gap weight
(``Settings.soft_end_weight = None``).  The shoulders' factor is decided beside them
(``test_interpolation_shoulder_torque.py``); its announcement and record are tested here.

The Rajagopal run's case needs the evaluation data (``VIDEOMOCAP_EVALDATA`` or
``../shared/evaldata``) and is skipped without it.
"""

import importlib.util
import os
from pathlib import Path

import numpy as np
import pytest

from solvers.log import Log
from test_interpolation import make_scene  # noqa: E402  (tests/solvers is on sys.path)

pytestmark = pytest.mark.usefixtures("private_function_cache")

ROOT = Path(__file__).resolve().parents[2]
EVALDATA = Path(os.environ.get("VIDEOMOCAP_EVALDATA") or ROOT.parent / "shared" / "evaldata")


@pytest.mark.parametrize("motion, force, gap, want_force, want_gap", [
    ("walk", None, None, "GROUNDED_FORCE_WEIGHT", "GROUNDED_SOFT_END_WEIGHT"),
    ("jump", None, None, "FLIGHT_FORCE_WEIGHT", "FLIGHT_SOFT_END_WEIGHT"),
    ("jump", 1e-3, None, 1e-3, "FLIGHT_SOFT_END_WEIGHT"),
    ("walk", 30, 5e3, 30.0, 5e3), ("jump", 0.0, 0.0, 0.0, 0.0)])
def test_the_force_and_gap_weights_are_heavier_for_an_actor_that_flies(motion, force, gap, want_force,
                                                                        want_gap):
    from solvers.interpolation import problem as pr
    _, capture, truth, kr = make_scene(motion, keyframes=3)
    prob = pr.build_problem(capture, kr, "athlete", pr.Settings(force_weight=force, soft_end_weight=gap))
    assert bool(prob.flights) == (motion == "jump")
    s = prob.settings
    assert isinstance(s.force_weight, float) and isinstance(s.soft_end_weight, float)
    decided = [getattr(pr, w) if isinstance(w, str) else w for w in (want_force, want_gap)]
    assert [s.force_weight, s.soft_end_weight] == decided


def test_settings_accept_none_and_refuse_a_bad_force_or_gap_weight():
    from solvers.interpolation.problem import Settings
    Settings(force_weight=None, soft_end_weight=None).validate()
    for bad in (-1.0, float("inf"), float("nan"), "3"):
        with pytest.raises(ValueError, match="settings.force_weight"):
            Settings(force_weight=bad).validate()
        with pytest.raises(ValueError, match="settings.soft_end_weight"):
            Settings(soft_end_weight=bad).validate()


@pytest.mark.parametrize("motion, said, field, constant", [
    ("jump", "forces are spread over each stance", "force_weight", "FLIGHT_FORCE_WEIGHT"),
    ("walk", "arms swing from the shoulders", "shoulder_torque_factor", "GROUNDED_SHOULDER_TORQUE_FACTOR")])
def test_a_weight_decided_per_actor_is_announced_and_recorded_per_segment(motion, said, field, constant):
    from solvers.interpolation import problem as pr
    from solvers.interpolation.pipeline import interpolate
    _, capture, truth, kr = make_scene(motion, keyframes=3)
    value = getattr(pr, constant)
    log = Log()
    a = interpolate(capture, kr, log, pr.Settings()).actors[0]
    assert a.converged, a.diagnostics["message"]
    assert any(said in t for _, t in log.messages)
    assert {s[field] for s in a.diagnostics["segments"]} == {value}
    # asked for, it is not announced
    asked = Log()
    interpolate(capture, kr, asked, pr.Settings(**{field: value}))
    assert not any(said in t for _, t in asked.messages)


needs_run = pytest.mark.skipif(not (EVALDATA / "opensim" / "rajagopal_run").is_dir(),
                               reason="evaluation data absent")


def _bench():
    spec = importlib.util.spec_from_file_location("bench_grf", ROOT / "benchmarks" / "grf_opensim.py")
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    return bench


@needs_run
def test_a_runners_ground_force_follows_the_plates_with_the_flying_default():
    """The Rajagopal run's short window (``benchmarks/grf_opensim.py --quick``, seed 0,
    given soles), against the plates: with the light weight of a walker a straight leg
    takes each landing in one frame of several body weights, and stance frames next to it
    carry nothing.  Measured: the vertical force's error 88.2 -> 42.1 % of the body
    weight, its correlation with the plates 0.74 -> 0.92 (the fore-aft force's 23.5 ->
    10.5 %)."""
    from solvers import stages
    from solvers.formats import parse_capture
    from solvers.interpolation.pipeline import interpolate
    from solvers.interpolation import problem as pr
    bench = _bench()
    loader, _, quick = bench.TRIALS["run"]
    motion = loader(str(EVALDATA), fps=60.0, time_range=quick)
    doc, _ = bench.build_capture(motion, "known", 0, True)
    capture = parse_capture(doc)
    kr = stages.get_stage("keyframes")(capture, Log())
    ref = motion.meta["reference"]
    figures = {}
    for label, settings in (("walker's", pr.Settings(force_weight=pr.GROUNDED_FORCE_WEIGHT,
                                                     soft_end_weight=pr.GROUNDED_SOFT_END_WEIGHT)),
                            ("default", pr.Settings())):
        a = interpolate(capture, kr, Log(), settings).actors[0]
        assert a.converged, (label, a.diagnostics["message"])
        feet = bench.foot_forces(a, motion, np.eye(3))
        idx = np.asarray(a.frames) - motion.frame_start
        figures[label] = bench.grf_figures((feet["L"] + feet["R"])[idx], ref.total_force()[idx], motion)
    light, heavy = figures["walker's"], figures["default"]
    (light_rmse, light_r), (heavy_rmse, heavy_r) = light["vert"], heavy["vert"]
    assert heavy_rmse < 0.7 * light_rmse, figures
    assert heavy_r > light_r + 0.05, figures
