"""A stationary contact over many keyframes: the chain of its rows keeps the foot in place.

The evaluation-data case needs the recordings (``$VIDEOMOCAP_EVALDATA`` or
``../shared/evaldata``) and is skipped without them.
"""

import os
from pathlib import Path

import numpy as np
import pytest

from solvers import names, scenes, stages
from solvers.formats import parse_capture
from solvers.keyframes.camera import CameraModel
from solvers.keyframes.energy import Energy, Weights, stationary_pair_sigma
from solvers.keyframes.problem import build_problem
from solvers.log import Log

ROOT = Path(__file__).resolve().parents[2]
EVALDATA = Path(os.environ.get("VIDEOMOCAP_EVALDATA") or ROOT.parent / "shared" / "evaldata")


def test_each_pair_of_a_longer_chain_is_held_tighter():
    """One pair keeps the full width; n pairs share it as a random walk's steps do."""
    assert stationary_pair_sigma(0.03, 1) == pytest.approx(0.03)
    assert stationary_pair_sigma(0.03, 4) == pytest.approx(0.015)
    assert stationary_pair_sigma(0.03, 9) == pytest.approx(0.01)
    # the chain's end-to-end width stays the width at any length
    for n in (1, 2, 5, 20):
        assert np.sqrt(n) * stationary_pair_sigma(0.03, n) == pytest.approx(0.03)


def test_the_energy_weighs_each_contact_s_pairs_by_its_own_chain():
    m = scenes.procedural_jump(fps=30.0)
    cam = scenes.static_camera(m, 1280, 720)
    doc, _ = scenes.make_capture(m, cam, keyframes=8, noise_px=1.0, seed=0, extrinsics="static",
                                 known_focal=True)
    problem = build_problem(parse_capture(doc))
    lengths = {len(c.keys) - 1 for c in problem.stationary}
    assert len(lengths) > 1                  # chains of different lengths in one problem
    cm = CameraModel(problem.K, problem.R, problem.t, problem.focal, problem.principal)
    e = Energy(problem, cm, Weights(), 0.3, 0.0)
    X = np.random.default_rng(0).normal(size=(problem.K, len(names.POINTS), 3))
    r = e.cross_terms(X)
    i = 0
    for c in problem.stationary:
        sig = 0.03 / np.sqrt(len(c.keys) - 1)
        for k1, k2 in zip(c.keys[:-1], c.keys[1:]):
            np.testing.assert_allclose(r[i], (X[k2, c.point] - X[k1, c.point]) / sig, rtol=1e-12)
            i += 1
    assert i == len(r)


needs_cmu = pytest.mark.skipif(not (EVALDATA / "cmu_fairmotion" / "01_01.bvh").is_file(),
                               reason="needs ../shared/evaldata (CMU 01_01)")


@needs_cmu
def test_many_keyframes_on_a_planted_foot_leave_it_where_the_interpolation_accepts_it():
    """CMU 01_01's first stance (frames 1-54) under five keyframes 12 frames apart: with the
    full width on every pair the key poses put the left ankle 9.7 cm apart, and the
    interpolation refused them (contact_moves, over its 8 cm)."""
    from benchmarks import interpolation as table1
    from solvers.interpolation import problem as pr

    motion = table1.load("cmu", True)
    camera = table1.static_camera(motion)
    doc, _ = scenes.make_capture(motion, camera, keyframes=scenes.keyframes_every(motion, 12),
                                 noise_px=2.0, track_points=list(table1.TRACKED), seed=0)
    capture = parse_capture(doc)
    kr = stages.get_stage("keyframes")(capture, Log())
    ka = kr.actors[0]
    X = np.asarray(ka.joints_world)
    frames = np.asarray(ka.frames)
    spreads = []
    for c in capture.actors[0].contacts:
        keys = np.flatnonzero((frames >= c.start) & (frames <= c.end))
        if c.kind == "ground" and len(keys) > 1:
            P = X[keys, names.POINT_INDEX[c.point], :2]
            spreads.append(2 * np.linalg.norm(P - P.mean(axis=0), axis=1).max())
    assert max(spreads) < 0.08
    settings = pr.Settings().for_key_poses(ka.extra.get("key_pose_sigma"))
    pr.build_problem(capture, kr, ka.name, settings)          # no contact_moves
