"""The limbs' swing, pulled firmly to find the basin, then lightly (``relax.py``).

The generated walk with two keyframes a gait cycle apart: the key poses' interpolation
says the limbs do not swing, and the firm pull holds them back where the images see the
swing along the viewing rays.  Relaxed, the swing comes back.  The clavicles' own pull
is checked on table 1's run (needs ``../shared/evaldata``; skipped without it).
"""

import os
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from solvers.interpolation import problem as pr
from solvers.interpolation import relax
from solvers.interpolation.pipeline import interpolate
from solvers.log import Log
from solvers.skeleton import DOF_NAMES, forward_kinematics

from test_interpolation import make_scene  # noqa: E402  (tests/solvers is on sys.path)

pytestmark = pytest.mark.usefixtures("private_function_cache")
ROOT = Path(__file__).resolve().parents[2]
EVALDATA = Path(os.environ.get("VIDEOMOCAP_EVALDATA") or ROOT.parent / "shared" / "evaldata")


@pytest.fixture(scope="module")
def walk():
    doc, capture, truth, kr = make_scene("walk", keyframes=2)
    out = {}
    for w in (None, pr.Settings().swing_prior_weight):
        log = Log()
        out[w] = (interpolate(capture, kr, log, pr.Settings(swing_prior_weight=w)).actors[0], log)
    return capture, truth, kr, out


def _error_cm(actor, truth):
    X = forward_kinematics(actor.dof_values, truth.lengths)
    return 100.0 * float(np.linalg.norm(X - truth.points[actor.frames - 1], axis=-1).mean())


def test_swing_dofs_are_the_limbs_flexion_and_get_their_own_weight():
    names = {DOF_NAMES[i] for i in pr.swing_dofs()}
    assert names == {f"{b}.{s}.flex" for b in pr.SWING_BONES for s in "LR"}
    w = pr.prior_weights(pr.Settings(prior_weight=10.0, out_of_plane_prior_weight=100.0,
                                     swing_prior_weight=2.0))
    assert np.all(w[pr.swing_dofs()] == 2.0)
    assert np.all(w[pr.out_of_plane_dofs()] == 100.0)
    assert np.all(w[pr.clavicle_dofs()] == pr.Settings().clavicle_prior_weight)
    rest = np.setdiff1d(np.arange(len(DOF_NAMES)),
                        np.r_[pr.swing_dofs(), pr.out_of_plane_dofs(), pr.clavicle_dofs()])
    assert np.all(w[rest] == 10.0)
    # the firm settings pull the swing as the other in-plane dofs
    firm = pr.prior_weights(pr.firm_settings(pr.Settings(prior_weight=10.0, swing_prior_weight=2.0)))
    assert np.all(firm[pr.swing_dofs()] == 10.0)
    for bad in (-1.0, float("inf"), "2"):
        with pytest.raises(ValueError, match="swing_prior_weight"):
            pr.Settings(swing_prior_weight=bad).validate()


def test_the_clavicles_have_their_own_weight_between_the_others():
    names = {DOF_NAMES[i] for i in pr.clavicle_dofs()}
    assert names == {f"clavicle.{s}.{d}" for s in "LR" for d in ("elevate", "protract")}
    assert not set(pr.clavicle_dofs()) & (set(pr.out_of_plane_dofs()) | set(pr.swing_dofs()))
    s = pr.Settings()
    assert s.prior_weight < s.clavicle_prior_weight < s.out_of_plane_prior_weight
    w = pr.prior_weights(pr.Settings(clavicle_prior_weight=7.0))
    assert np.all(w[pr.clavicle_dofs()] == 7.0)
    assert w[DOF_NAMES.index("humerus.L.flex")] == s.swing_prior_weight
    for bad in (-1.0, float("inf"), "30"):
        with pytest.raises(ValueError, match="clavicle_prior_weight"):
            pr.Settings(clavicle_prior_weight=bad).validate()


def test_relaxing_needs_the_images_and_a_lighter_pull():
    assert relax.relaxing(pr.Settings())
    assert not relax.relaxing(pr.Settings(swing_prior_weight=None))
    assert not relax.relaxing(pr.Settings(swing_prior_weight=10.0, prior_weight=10.0))
    assert not relax.relaxing(pr.Settings(image_weight=0.0))
    # or a lighter acceleration weight alone (once the weight is decided)
    smoother = pr.Settings(swing_prior_weight=None, relaxed_accel_factor=0.2).for_flights([(10, 20)])
    assert relax.relaxing(smoother)
    assert not relax.relaxing(pr.Settings(swing_prior_weight=None).for_flights([(10, 20)]))
    assert not relax.relaxing(replace(smoother, image_weight=0.0))


def test_the_relaxed_acceleration_factor_scales_the_relaxed_pass_once_and_is_validated():
    s = pr.Settings(relaxed_accel_factor=0.2).for_flights([(3, 9)])
    light = relax.relaxed_settings(s)
    assert light.accel_weight == pytest.approx(0.2 * pr.ACCEL_WEIGHT)
    assert light.relaxed_accel_factor == 1.0           # relaxed once, not again
    assert relax.relaxed_settings(light) == light
    assert relax.relaxed_settings(pr.Settings().for_flights([])) == pr.Settings().for_flights([])
    for bad in (0.0, -0.2, 1.5, float("nan"), "0.2", None):
        with pytest.raises(ValueError, match="relaxed_accel_factor"):
            pr.Settings(relaxed_accel_factor=bad).validate()


def test_the_relaxed_swing_comes_nearer_the_walk(walk):
    _, truth, _, out = walk
    firm, _ = out[None]
    light, _ = out[pr.Settings().swing_prior_weight]
    assert firm.diagnostics["status"] == light.diagnostics["status"] == "converged"
    assert not any("relaxed" in d for d in firm.diagnostics["segments"])
    for d in light.diagnostics["segments"]:
        assert d["relaxed"]["kept"] and d["relaxed"]["status"] == "converged", d
        assert 0 < d["relaxed"]["iterations"] <= relax.RELAX_MAX_ITER
        assert d["iterations"] > d["relaxed"]["iterations"]          # both passes counted
    # measured: 2.54 -> 2.32 cm
    assert _error_cm(light, truth) < _error_cm(firm, truth) - 0.1


def test_a_relaxed_pass_that_does_not_converge_keeps_the_firm_motion(walk, monkeypatch):
    capture, _, kr, out = walk
    firm, _ = out[None]
    monkeypatch.setattr(relax, "RELAX_MAX_ITER", 1)
    log = Log()
    a = interpolate(capture, kr, log, pr.Settings()).actors[0]
    assert a.diagnostics["status"] == "converged"
    for d in a.diagnostics["segments"]:
        assert not d["relaxed"]["kept"] and d["relaxed"]["status"] == "not_converged"
    assert np.allclose(a.dof_values, firm.dof_values, atol=1e-9)
    # and the firm motion's own torques and root residual, not the relaxed pass's last
    # iterate's (the program's arrays are reused by its next solve)
    assert np.allclose(a.torque_values, firm.torque_values, atol=1e-6)
    for key in ("root_residual_force_N_max", "root_residual_torque_Nm_max"):
        assert a.diagnostics[key] == pytest.approx(firm.diagnostics[key], abs=1e-9)
    assert any("firm pull's motion is kept" in t and "frames 1.." in t for _, t in log.messages)


def test_a_reweighted_program_solves_as_one_built_with_the_light_pull(walk):
    """The relaxed pass reuses the firm pass's program (``SegmentProgram.reweight``): from
    the same start it must reach what a program built with the light pull reaches, so the
    prior's value, gradient and constant Hessian all moved with the weights."""
    from solvers.interpolation.transcription import SegmentProgram
    capture, truth, kr, _ = walk
    prob = pr.build_problem(capture, kr, capture.actors[0].name)
    seg = prob.segment(0)
    program = SegmentProgram(relax.firm_problem(prob), seg)
    firm = program.solve()
    assert firm.status == "converged"
    fresh = SegmentProgram(prob, seg).solve(x_init=firm.x, ipopt_options=relax.relaxed_ipopt_options())
    assert program.reweight(prob.settings)
    again = program.solve(x_init=firm.x, ipopt_options=relax.relaxed_ipopt_options())
    assert again.iterations == fresh.iterations
    assert again.stats["objective"] == pytest.approx(fresh.stats["objective"], rel=1e-9)
    assert np.allclose(again.q, fresh.q, atol=1e-7)
    assert not np.allclose(again.q, firm.q, atol=1e-4)       # the lighter pull moved the swing
    # the acceleration weight too (the relaxed pass of a flying actor): as if built with it
    smooth = replace(prob.settings, accel_weight=0.2 * prob.settings.accel_weight)
    fresh = SegmentProgram(replace(prob, settings=smooth), seg).solve(
        x_init=firm.x, ipopt_options=relax.relaxed_ipopt_options())
    assert program.reweight(smooth)
    again = program.solve(x_init=firm.x, ipopt_options=relax.relaxed_ipopt_options())
    assert again.iterations == fresh.iterations
    assert again.stats["objective"] == pytest.approx(fresh.stats["objective"], rel=1e-9)
    assert np.allclose(again.q, fresh.q, atol=1e-7)
    # only the pull and the smoothing may change; a weight of zero changes the Hessian's
    # pattern: a new program
    with pytest.raises(ValueError, match="prior and acceleration weights"):
        program.reweight(replace(prob.settings, torque_weight=2.0 * prob.settings.torque_weight))
    flat = replace(relax.firm_problem(prob).settings, accel_weight=0.0)
    bare = SegmentProgram(replace(prob, settings=flat), seg)
    before = bare.orc.w_prior.copy()
    assert not bare.reweight(replace(flat, swing_prior_weight=0.0))
    assert np.array_equal(bare.orc.w_prior, before) and bare.prob.settings == flat


@pytest.fixture(scope="module")
def jump():
    doc, capture, truth, kr = make_scene("jump")
    out = {}
    for factor in (1.0, 0.2):
        out[factor] = interpolate(capture, kr, Log(), pr.Settings(relaxed_accel_factor=factor)).actors[0]
    return capture, kr, truth, out


def test_with_the_relaxed_acceleration_factor_a_flying_actor_is_smoothed_less_once_its_basin_is_found(jump):
    _, _, truth, out = jump
    firm, light = out[1.0], out[0.2]
    assert firm.diagnostics["status"] == light.diagnostics["status"] == "converged"
    w = 0.2 * pr.ACCEL_WEIGHT
    assert not any("accel_weight" in d for d in firm.diagnostics["segments"] if "loosened" not in d)
    relaxed = [d for d in light.diagnostics["segments"] if d["relaxed"]["kept"]]
    assert relaxed
    for d in relaxed:
        # the weight it was solved with, for a re-solve; not loosened again (as light already)
        assert d["accel_weight"] == d["relaxed"]["accel_weight"] == pytest.approx(w)
        assert "loosened" not in d
    assert _error_cm(light, truth) < _error_cm(firm, truth)


def test_a_smoother_pass_that_wanders_falls_back_to_the_light_pull_alone(jump, monkeypatch):
    capture, kr, _, out = jump
    monkeypatch.setattr(relax, "SMOOTHER_MAX_ITER", 1)
    a = interpolate(capture, kr, Log(), pr.Settings(relaxed_accel_factor=0.2)).actors[0]
    assert a.diagnostics["status"] == "converged"
    segments = [d for d in a.diagnostics["segments"] if "relaxed" in d]     # not the loosened ones
    assert segments
    for d in segments:
        tried = d["relaxed"]["tried"]
        assert d["relaxed"]["kept"] and len(tried) == 1 and tried[0]["status"] == "not_converged"
        assert tried[0]["accel_weight"] == pytest.approx(0.2 * pr.ACCEL_WEIGHT)
        assert "accel_weight" not in d["relaxed"]
    # from the same firm solution, the default relaxed pass: the same motion
    assert np.allclose(a.dof_values, out[1.0].dof_values, atol=1e-9)


def test_by_default_the_relaxed_pass_keeps_the_acceleration_weight(walk):
    _, _, _, out = walk
    light, _ = out[pr.Settings().swing_prior_weight]
    for d in light.diagnostics["segments"]:
        assert d["relaxed"]["kept"] and "accel_weight" not in d and "accel_weight" not in d["relaxed"]


def _bench_interpolation():
    import importlib.util
    spec = importlib.util.spec_from_file_location("bench_interp", ROOT / "benchmarks" / "interpolation.py")
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    return bench


needs_run = pytest.mark.skipif(not (EVALDATA / "deepmimic" / "humanoid3d_run.txt").is_file(),
                               reason="needs ../shared/evaldata (the DeepMimic run)")


@needs_run
def test_a_runner_swings_the_arm_back_from_the_shoulder_not_by_shrugging():
    # table 1's run, true key poses 23 frames apart: the recording's left arm swings 1 rad
    # back from the shoulder; no tracked point is on the shoulder, so at the in-plane pull a
    # clavicle rose instead (0.78 rad, the recording's 0.06)
    bench = _bench_interpolation()
    capture, truth, kr = bench.scene(bench.load("run", True), seed=0)
    elevate = [DOF_NAMES.index(f"clavicle.{s}.elevate") for s in "LR"]
    out = {}
    for w in (pr.Settings().prior_weight, pr.Settings().clavicle_prior_weight):
        a = interpolate(capture, kr, Log(), pr.Settings(clavicle_prior_weight=w)).actors[0]
        assert a.diagnostics["status"] == "converged"
        q = np.asarray(a.dof_values)
        shrug = float(np.abs(q[:, elevate] - truth.q[np.asarray(a.frames) - 1][:, elevate]).max())
        out[w] = shrug, _error_cm(a, truth)
    (shrug_weak, err_weak), (shrug, err) = out.values()
    assert shrug_weak > 0.5
    assert shrug < 0.5 * shrug_weak
    assert err < err_weak - 0.5
