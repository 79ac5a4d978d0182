"""The shoulders' torque factor (``Settings.shoulder_torque_factor = None``): decided per
actor, heavy for one that never flies (a walker's arms swing as pendulums), 1 for one
that flies.

Table 1's walk needs the evaluation data (``VIDEOMOCAP_EVALDATA`` or
``../shared/evaldata``) and is skipped without it.
"""

import importlib.util
import os
from pathlib import Path

import numpy as np
import pytest

from solvers import names
from solvers.log import Log
from solvers.skeleton import DOF_NAMES, forward_kinematics
from test_interpolation import make_scene  # noqa: E402  (tests/solvers is on sys.path)

pytestmark = pytest.mark.usefixtures("private_function_cache")

ROOT = Path(__file__).resolve().parents[2]
EVALDATA = Path(os.environ.get("VIDEOMOCAP_EVALDATA") or ROOT.parent / "shared" / "evaldata")


@pytest.mark.parametrize("motion, given, want", [
    ("walk", None, "GROUNDED_SHOULDER_TORQUE_FACTOR"), ("jump", None, 1.0),
    ("walk", 1, 1.0), ("jump", 300, 300.0)])
def test_the_shoulders_torques_weigh_more_for_an_actor_that_never_flies(motion, given, want):
    from solvers.interpolation import problem as pr
    _, capture, truth, kr = make_scene(motion, keyframes=3)
    prob = pr.build_problem(capture, kr, "athlete", pr.Settings(shoulder_torque_factor=given))
    assert bool(prob.flights) == (motion == "jump")
    factor = prob.settings.shoulder_torque_factor
    assert isinstance(factor, float)
    assert factor == (getattr(pr, want) if isinstance(want, str) else want)
    w = pr.torque_weights(prob.settings)
    shoulders = [i - 6 for i, d in enumerate(DOF_NAMES) if d.startswith("humerus.")]
    assert len(w) == len(DOF_NAMES) - 6 and len(shoulders) == 6
    assert np.all(w[shoulders] == factor) and np.all(np.delete(w, shoulders) == 1.0)


@pytest.mark.parametrize("point, factor", [("wrist.R", 1.0), ("elbow.L", 1.0),
                                           ("toe.L", "GROUNDED_SHOULDER_TORQUE_FACTOR")])
def test_an_arm_holding_a_support_keeps_the_bodys_torque_scale(point, factor):
    """A fixed contact on an arm (a hand on a bar): the shoulder carries the body there, so
    its torques are not weighed as a free arm's."""
    import copy
    from solvers.formats import parse_capture
    from solvers.interpolation import problem as pr
    from solvers.interpolation.reference import keyframe_result_from_truth
    doc, _, truth, _ = make_scene("walk", keyframes=3)
    doc = copy.deepcopy(doc)
    doc["actors"][0]["contacts"].append({"kind": "fixed", "point": point, "start": 3, "end": 8})
    capture = parse_capture(doc)
    prob = pr.build_problem(capture, keyframe_result_from_truth(capture, truth), "athlete")
    assert not prob.flights
    assert prob.settings.shoulder_torque_factor == (getattr(pr, factor) if isinstance(factor, str) else factor)


def test_settings_refuse_a_bad_shoulder_factor():
    from solvers.interpolation.problem import Settings
    Settings(shoulder_torque_factor=None).validate()
    for bad in (-1.0, float("inf"), float("nan"), "3"):
        with pytest.raises(ValueError, match="settings.shoulder_torque_factor"):
            Settings(shoulder_torque_factor=bad).validate()


def test_the_factor_weighs_the_shoulders_torques_in_the_objective_and_its_gradient():
    from solvers.interpolation import problem as pr
    from solvers.interpolation.layout import Layout, initial_guess
    from solvers.interpolation.oracle import Oracle
    from solvers.interpolation.transcription import initial_forces
    _, capture, truth, kr = make_scene("walk", keyframes=3)
    orcs = []
    for factor in (1.0, 2000.0):
        prob = pr.build_problem(capture, kr, "athlete", pr.Settings(shoulder_torque_factor=factor))
        seg = prob.segment(0)
        lay = Layout(seg, prob.dt, prob.settings)
        orcs.append(Oracle(prob, seg, lay))
    light, heavy = orcs
    x = initial_guess(prob, seg, lay)
    initial_forces(light, x)
    x = x + np.random.default_rng(0).normal(size=x.size) * 1e-3
    u = light.evaluate(x)["u"]
    shoulders = [i - 6 for i, d in enumerate(DOF_NAMES) if d.startswith("humerus.")]
    extra = light.w_torque * 1999.0 * float(np.sum(u[:, shoulders] ** 2))
    assert extra > 0
    assert heavy.f(x) - light.f(x) == pytest.approx(extra, rel=1e-9)
    _, grad = heavy.grad_f(x)
    eps = 1e-6
    for i in np.random.default_rng(1).choice(lay.n_ctrl, 12, replace=False):
        e = np.zeros_like(x)
        e[i] = eps
        fd = (heavy.f(x + e) - heavy.f(x - e)) / (2 * eps)
        assert fd == pytest.approx(grad[i], rel=1e-5, abs=1e-5)


needs_walk = pytest.mark.skipif(not (EVALDATA / "deepmimic" / "humanoid3d_walk.txt").is_file(),
                                reason="needs ../shared/evaldata (the DeepMimic walk)")


@needs_walk
def test_a_walkers_arm_swings_back_where_the_images_cannot_tell_its_depth():
    """Table 1's walk, true key poses at its two ends (both with the arms forward), noise
    seed 0: the left arm swings back mid-clip, along the camera's rays, and at the whole
    body's torque scale the key poses' interpolation held it forward (its wrist 18 cm off
    there, reprojecting within the noise).  Measured: the left wrist 4.6 -> 1.7 cm mean,
    all joints 2.90 -> 2.30 cm."""
    from solvers.interpolation import problem as pr
    from solvers.interpolation.pipeline import interpolate
    spec = importlib.util.spec_from_file_location("bench_interp", ROOT / "benchmarks" / "interpolation.py")
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    capture, truth, kr = bench.scene(bench.load("walk", True), seed=0)
    wrist = names.POINT_INDEX["wrist.L"]
    out = {}
    for factor in (1.0, None):
        a = interpolate(capture, kr, Log(), pr.Settings(shoulder_torque_factor=factor)).actors[0]
        assert a.diagnostics["status"] == "converged"
        lengths = np.array([a.bone_lengths_m[b] for b in names.BONES])
        err = np.linalg.norm(forward_kinematics(a.dof_values, lengths) - truth.points, axis=-1) * 100
        out[factor] = float(err[:, wrist].mean()), float(err.mean())
    (wrist_light, all_light), (wrist_heavy, all_heavy) = out.values()
    assert wrist_heavy < 0.5 * wrist_light, out
    assert all_heavy < all_light - 0.3, out
