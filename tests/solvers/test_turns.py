"""Which way the body turns between keyframes (solvers.interpolation.turns).

The cartwheel test reads DeepMimic's cartwheel from the evaluation data (``$VIDEOMOCAP_EVALDATA``
or ``../shared/evaldata``) and is skipped without it; about 20 s.
"""

import os
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from solvers.interpolation import problem as pr
from solvers.interpolation.turns import AMBIGUOUS_TURN_RAD, YAW, choose_turns

from test_interpolation import make_scene, solve  # noqa: E402  (tests/solvers is on sys.path)

ROOT = Path(__file__).resolve().parents[2]
EVALDATA = Path(os.environ.get("VIDEOMOCAP_EVALDATA") or ROOT.parent / "shared" / "evaldata")


def test_key_yaws_a_full_turn_off_are_brought_back_and_the_poses_are_the_same():
    from solvers.skeleton import forward_kinematics
    _, capture, truth, kr = make_scene("walk", keyframes=4)
    prob = pr.build_problem(capture, kr, "athlete")
    spun = prob.key_q.copy()
    spun[1:, YAW] += 2 * np.pi * np.array([1, -2, 3])[:len(spun) - 1]     # as a wrapping stage hands them
    assert np.all(np.abs(np.diff(prob.key_q[:, YAW])) < AMBIGUOUS_TURN_RAD)
    key_q, flipped = choose_turns(replace(prob, key_q=spun))
    assert flipped == []
    np.testing.assert_allclose(key_q, prob.key_q, atol=1e-12)
    np.testing.assert_allclose(forward_kinematics(spun, prob.lengths), forward_kinematics(key_q, prob.lengths),
                               atol=1e-9)


@pytest.mark.skipif(not (EVALDATA / "deepmimic" / "humanoid3d_cartwheel.txt").is_file(),
                    reason="DeepMimic's cartwheel is not in the evaluation data")
def test_a_cartwheel_turns_the_way_its_frames_show():
    """The keyframe stage's key poses of the cartwheel turn 193 degrees between keyframes 28
    and 55: on the nearest branch (167 degrees back) the motion unwinds the wrong way round.
    The tracked frames choose the long way, and the result follows the recording."""
    import sys
    sys.path.insert(0, str(ROOT))
    from benchmarks import interpolation as bench
    m = bench.load("cartwheel", True, contacts={"height_tol_m": 0.03})
    capture, truth, kr = bench.scene(m, seed=0, estimated=True, hands=True)
    prob = pr.build_problem(capture, kr, "athlete")
    key_q, flipped = choose_turns(prob)
    assert [f[:2] for f in flipped] == [(28, 55)]
    a, b, e_near, e_kept = flipped[0]
    assert e_kept < 0.5 * e_near
    truth_turn = truth.q[54, YAW] - truth.q[27, YAW]                  # about +191 degrees
    assert abs((key_q[2, YAW] - key_q[1, YAW]) - truth_turn) < np.radians(20)
    result, log = solve(capture, kr)
    r = result.actors[0]
    err = np.linalg.norm(np.asarray(r.joints_world) - truth.points[np.asarray(r.frames) - 1], axis=-1).mean()
    assert r.converged and err < 0.09, err                               # 11.9 cm the short way round
    assert any("the long way round" in t for _, t in log.messages)
