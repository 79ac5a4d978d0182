"""The body weight the contact forces carry (solvers.interpolation.weight_balance).

The Rajagopal run's case needs the evaluation data (``VIDEOMOCAP_EVALDATA`` or
``../shared/evaldata``) and is skipped without it; about 5 s.
"""

import importlib.util
import os
from pathlib import Path

import numpy as np
import pytest

from solvers.interpolation.weight_balance import WEIGHT_BALANCE_TOL, weight_balance

ROOT = Path(__file__).resolve().parents[2]
EVALDATA = Path(os.environ.get("VIDEOMOCAP_EVALDATA") or ROOT.parent / "shared" / "evaldata")
G = 9.81
DT = 1.0 / 60.0


def test_standing_and_free_fall_balance():
    n = 30
    carried, needed, unexplained = weight_balance(np.ones(n), np.full(n, 1.0), DT, G)
    assert carried == pytest.approx(1.0) and needed == pytest.approx(1.0)
    assert np.abs(unexplained).max() < 1e-12
    t = np.arange(n) * DT
    fall = 1.0 + 0.5 * t - 0.5 * G * t ** 2           # a ballistic arc: nothing carries it
    carried, needed, unexplained = weight_balance(np.zeros(n), fall, DT, G)
    assert carried == 0.0 and needed == pytest.approx(0.0, abs=1e-9)


def test_a_velocity_jump_no_force_explains_is_found_at_its_frame():
    # the centre of mass stands still, then rises at 0.3 m/s from frame 10: a jump of
    # velocity at frame 10, with the forces of standing all along
    n = 30
    c = np.ones(n)
    c[11:] += 0.3 * DT * np.arange(1, n - 10)
    carried, needed, unexplained = weight_balance(np.ones(n), c, DT, G)
    assert carried == pytest.approx(1.0)
    assert needed == pytest.approx(1.0 + 0.3 / (G * DT) / (n - 2))
    assert int(np.argmax(np.abs(unexplained))) == 10
    assert unexplained[10] == pytest.approx(0.3 / (G * DT))            # 1.8 body weights for a frame
    assert np.abs(np.delete(unexplained, 10)).max() < 1e-9


def test_inputs_are_checked():
    with pytest.raises(ValueError, match="vertical_bw, com_z"):
        weight_balance(np.ones(5), np.ones(4), DT, G)
    with pytest.raises(ValueError, match="at least 3 frames"):
        weight_balance(np.ones(2), np.ones(2), DT, G)
    with pytest.raises(ValueError, match="dt, g"):
        weight_balance(np.ones(5), np.ones(5), 0.0, G)


def _run_capture():
    spec = importlib.util.spec_from_file_location("bench_grf", ROOT / "benchmarks" / "grf_opensim.py")
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    from solvers import stages
    from solvers.formats import parse_capture
    from solvers.log import Log
    loader, _, quick = bench.TRIALS["run"]
    motion = loader(str(EVALDATA), fps=60.0, time_range=quick)
    doc, _ = bench.build_capture(motion, "known", 0, True)
    capture = parse_capture(doc)
    return capture, stages.get_stage("keyframes")(capture, Log())


def _own_balance(a):
    from solvers import dynamics, names
    from solvers.interpolation import dynamics_link
    frames = np.asarray(a.frames)
    vertical = np.zeros(len(frames))
    for cf in a.contact_forces:
        vertical[cf.frames - frames[0]] += cf.force[:, 2]
    lengths = np.array([a.bone_lengths_m[b] for b in names.BONES])
    com = dynamics.com_position(a.dof_values, lengths, dynamics_link.body_parameters(lengths, a.mass_kg))
    return weight_balance(vertical / (a.mass_kg * G), com[:, 2], 1.0 / 60.0, G)


needs_run = pytest.mark.skipif(not (EVALDATA / "opensim" / "rajagopal_run").is_dir(),
                               reason="evaluation data absent")


@needs_run
def test_a_run_met_in_position_only_leaves_out_a_fifth_of_its_weight_and_says_so():
    """The Rajagopal run, keyframes in every stance (``benchmarks/grf_opensim.py --quick``),
    segments meeting in position only (``continuity="position"``, the paper's): they let
    the body sink towards the mid-stance keyframes and the velocity jump there stands in
    for the push.  Measured: the forces carry 79 % of the body weight where the motion
    needs 105 % (the full trial: 64 and 97 %)."""
    from solvers.interpolation.pipeline import interpolate
    from solvers.interpolation.problem import Settings
    from solvers.log import Log
    capture, kr = _run_capture()
    a = interpolate(capture, kr, Log(), Settings(continuity="position")).actors[0]
    d = a.diagnostics
    assert d["contact_force_weight_needed"] - d["contact_force_weight_carried"] > WEIGHT_BALANCE_TOL
    assert "velocity_pass" not in d
    # the figures are the result's own: its forces and its motion's centre of mass
    carried, needed, unexplained = _own_balance(a)
    assert d["contact_force_weight_carried"] == pytest.approx(carried, abs=1e-4)
    assert d["contact_force_weight_needed"] == pytest.approx(needed, abs=1e-4)
    frames = np.asarray(a.frames)
    interior = [int(k) for k in capture.actors[0].keyframes[1:-1]]
    worst = d["contact_force_weight_unexplained_keyframes"]
    assert worst and set(worst) <= set(interior)
    assert abs(unexplained[worst[0] - frames[0]]) == pytest.approx(
        max(abs(unexplained[k - frames[0]]) for k in interior))
    warned = [w for w in d["warnings"] if "of the body weight where the motion needs" in w]
    assert len(warned) == 1 and "not estimates to rely on" in warned[0] and "--continuity velocity" in warned[0]


@needs_run
def test_by_default_the_run_is_solved_again_continuous_in_velocity_and_carries_its_weight():
    """The same run by default (``continuity="auto"``): the check fails after the solve, the
    segments are solved again with the root's translational velocity held at the keyframes,
    and the forces then carry the weight."""
    from solvers.interpolation.pipeline import interpolate
    from solvers.log import Log
    capture, kr = _run_capture()
    a = interpolate(capture, kr, Log()).actors[0]
    d = a.diagnostics
    assert d["status"] == "converged"
    record = d["velocity_pass"]
    assert record["reason"] == "weight" and record["kept"] and record["held"] == "root translation"
    assert record["weight_gap_before"] < -WEIGHT_BALANCE_TOL
    assert abs(record["weight_gap_after"]) <= WEIGHT_BALANCE_TOL
    carried, needed, _ = _own_balance(a)
    assert abs(carried - needed) <= WEIGHT_BALANCE_TOL
    # held for the weight: the root's translational velocity, not the joints'
    assert d["root_velocity_jump_at_keyframes_max"] < 1e-6
    assert d["velocity_jump_at_keyframes_max"] > 0.1
    assert not any("where the motion needs" in w for w in d["warnings"])


@needs_run
# its re-simulation runs far off open-loop: reported as an infinite drift, no numpy overflow
@pytest.mark.filterwarnings("error::RuntimeWarning")
def test_where_the_root_alone_does_not_carry_the_weight_every_velocity_is_held_next():
    """The same run with Smooth Forces (the force rate 15): the root's velocity held alone
    still leaves the forces short by more than the tolerance, so every dof's velocity is
    held next, from that pass; the smaller gap is kept, and as it still misses, the result
    says so (measured: the gap -0.38 -> -0.16 body weights, 14 s)."""
    from solvers.interpolation.pipeline import interpolate
    from solvers.interpolation.problem import Settings
    from solvers.log import Log
    capture, kr = _run_capture()
    a = interpolate(capture, kr, Log(), Settings(key_poses="refit", force_rate_weight=15.0)).actors[0]
    d = a.diagnostics
    record = d["velocity_pass"]
    assert record["kept"] and record["held"] == "all"
    assert abs(record["weight_gap_after"]) < abs(record["weight_gap_before"])
    carried, needed, _ = _own_balance(a)
    assert carried - needed == pytest.approx(record["weight_gap_after"], abs=1e-3)
    warned = [w for w in d["warnings"] if "of the body weight where the motion needs" in w]
    assert (abs(carried - needed) > WEIGHT_BALANCE_TOL) == bool(warned)
    assert not warned or "it still misses" in warned[0]
