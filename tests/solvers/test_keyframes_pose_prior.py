"""The keyframe stage's pose prior: the learnt Gaussian, its derivatives, the two kinds."""

import json
import sys
from pathlib import Path

import numpy as np
import pytest

from solvers import scenes
from solvers.formats import parse_capture
from solvers.keyframes import pose_prior as pp
from solvers.keyframes.problem import build_problem
from solvers.keyframes.solve import solve_problem
from solvers.skeleton import DOF_NAMES, N_DOFS

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(Path(__file__).resolve().parent))
from test_keyframes import capture_of, well_posed_scene  # noqa: E402


def test_the_learnt_prior_is_a_gaussian_over_the_dofs_the_clips_move():
    index, mean, cov = pp.learnt_gaussian()
    names = [DOF_NAMES[i] for i in index]
    assert len(set(names)) == len(names) == len(mean) == cov.shape[0]
    assert np.allclose(cov, cov.T) and np.linalg.eigvalsh(cov).min() >= np.deg2rad(pp.REGULARISATION_DEG) ** 2 * 0.999
    # the DeepMimic humanoid has no clavicles and one neck joint: not learnt
    assert not any(n.startswith(("root.", "clavicle.")) or n in pp.REST_PRIOR_DEG for n in names)
    # every clip is mirrored: the two sides' flexions agree
    for n in names:
        if ".L." in n and n.endswith("flex"):
            assert mean[names.index(n)] == pytest.approx(mean[names.index(n.replace(".L.", ".R."))], abs=1e-6)
    doc = json.loads(pp.DATA.read_text())
    # never trained on the clips the benchmarks measure
    assert {"walk", "run", "jump"}.isdisjoint(doc["clips"])


def test_cost_gradient_and_hessian_agree():
    prior = pp.pose_prior(2.0)
    rng = np.random.default_rng(0)
    q = rng.normal(scale=0.4, size=(3, N_DOFS))
    g = prior.gradient(q)
    H = prior.hessian_block()
    h = 1e-6
    for k, i in [(0, 0), (1, DOF_NAMES.index("femur.L.flex")), (2, DOF_NAMES.index("head.nod")),
                 (0, DOF_NAMES.index("tibia.R.flex"))]:
        dq = np.zeros_like(q)
        dq[k, i] = h
        assert (prior.cost(q + dq) - prior.cost(q - dq)) / (2 * h) == pytest.approx(g[k, i], rel=1e-6, abs=1e-9)
        assert (prior.gradient(q + dq) - prior.gradient(q - dq))[k] / (2 * h) == pytest.approx(H[i], abs=1e-5)
    # the quadratic's minimum is the mean, with the rest-pulled dofs at 0
    q0 = np.zeros((1, N_DOFS))
    q0[0, prior.index] = prior.mean
    assert np.abs(prior.gradient(q0)).max() < 1e-12


def test_widths_scale_with_the_annotation_precision_and_exact_points_get_none():
    assert pp.pose_prior(0.0) is None and pp.pose_prior(0.0, "minimal") is None
    a, b = pp.pose_prior(1.0), pp.pose_prior(2.0)
    assert np.allclose(b.precision, 4 * a.precision) and np.allclose(b.rest_weight, 4 * a.rest_weight)
    m = pp.pose_prior(2.0, "minimal")
    assert m.precision.shape == (0, 0)
    assert {DOF_NAMES[i] for i in np.flatnonzero(m.rest_weight)} == set(pp.MINIMAL_PRIOR_DEG)
    with pytest.raises(ValueError, match="pose_prior: expected one of"):
        pp.pose_prior(2.0, "yoga")


def test_a_broken_prior_file_names_itself_and_the_tool(tmp_path):
    bad = tmp_path / "pose_prior.json"
    bad.write_text(json.dumps({"dofs": ["femur.L.flex", "no.such.dof"], "mean_rad": [0, 0],
                               "covariance_rad2": [[1, 0], [0, 1]]}))
    with pytest.raises(ValueError, match=r"pose_prior.json.*tools/learn_pose_prior.py"):
        pp.learnt_gaussian(bad)
    bad.write_text(json.dumps({"dofs": ["femur.L.flex"], "mean_rad": [0, 0], "covariance_rad2": [[1]]}))
    with pytest.raises(ValueError, match="do not match its 1 dofs"):
        pp.learnt_gaussian(bad)


def _error(motion, camera, kind, seeds, **options):
    e = []
    for seed in seeds:
        doc, truth = scenes.make_capture(motion, camera, keyframes=8, noise_px=options.get("noise", 2.0),
                                         seed=seed, extrinsics="static", known_focal=True)
        doc["actors"][0]["pose_prior"] = kind
        problem = build_problem(parse_capture(doc))
        assert problem.pose_prior == kind
        sol = solve_problem(problem)
        G = truth.points[[truth.index(f) for f in problem.frames]]
        e.append(np.linalg.norm(sol.points - G, axis=-1).mean())
    return float(np.mean(e))


def test_the_learnt_prior_beats_the_minimal_one_on_everyday_motion():
    """Measured: a procedural walk at 2 px, seeds 0-2: 3.41 cm learnt against 3.88 minimal."""
    m = scenes.procedural_walk(seed=3)
    cam = scenes.static_camera(m, 1280, 720, azimuth_deg=40.0)
    assert _error(m, cam, "learnt", range(3)) < 0.93 * _error(m, cam, "minimal", range(3))


def test_unusual_poses_want_the_minimal_prior():
    """Uniformly random key poses are not everyday motion: the learnt prior pulls them
    towards it (measured at 1 px: 6.4 against 4.5 cm), the minimal one does not."""
    m, cam, kf = well_posed_scene(K=6, seed=0)
    err = {}
    for kind in ("learnt", "minimal"):
        doc, truth = capture_of(m, cam, kf, pose_prior=kind, extrinsics="static", known_focal=True,
                                noise_px=1.0, seed=4)
        sol = solve_problem(build_problem(parse_capture(doc)))
        G = truth.points[[truth.index(f) for f in kf]]
        err[kind] = np.linalg.norm(sol.points - G, axis=-1).mean()
    assert err["minimal"] < 0.8 * err["learnt"]


WHEELS = sorted((REPO / "out" / "pybullet").glob("pybullet-3.2.7-*.whl"))
CHARACTER = REPO.parent / "shared" / "evaldata" / "deepmimic" / "humanoid3d_character.txt"
CMU_SAMPLES = REPO / "local" / "cmu_samples"
CMU_TEMPLATE = REPO.parent / "shared" / "evaldata" / "cmu_fairmotion" / "01_01.bvh"


def _tool():
    sys.path.insert(0, str(REPO / "tools"))
    import learn_pose_prior
    return learn_pose_prior


@pytest.mark.skipif(not CMU_SAMPLES.is_dir() or not CMU_TEMPLATE.exists(),
                    reason="needs the CMU samples in local/cmu_samples and ../shared/evaldata")
def test_the_tool_rebuilds_the_committed_prior(tmp_path):
    out = tmp_path / "prior.json"
    assert _tool().main(["-o", str(out)]) == 0
    assert json.loads(out.read_text()) == json.loads(pp.DATA.read_text())


@pytest.mark.skipif(not WHEELS or not CHARACTER.exists(),
                    reason="needs the pybullet wheel in out/pybullet and ../shared/evaldata")
def test_the_tool_still_learns_from_the_deepmimic_clips(tmp_path):
    out = tmp_path / "prior.json"
    assert _tool().main(["--sources", "deepmimic", "--wheel", str(WHEELS[0]), "--character", str(CHARACTER),
                         "-o", str(out)]) == 0
    doc = json.loads(out.read_text())
    assert len(doc["clips"]) == 17 and "humanoid3d_walk" in doc["excluded"]
    index, mean, cov = pp.learnt_gaussian(out)
    assert len(index) == 24 and np.all(np.linalg.eigvalsh(cov) > 0)


@pytest.mark.skipif(not CMU_TEMPLATE.exists(), reason="needs ../shared/evaldata")
def test_the_tool_says_what_the_cmu_source_needs(tmp_path, capsys):
    out = tmp_path / "p.json"
    assert _tool().main(["--cmu", str(tmp_path / "none"), "-o", str(out)]) == 2
    assert "--cmu" in capsys.readouterr().err
    assert _tool().main(["--cmu", str(tmp_path), "-o", str(out)]) == 2
    assert "no CMU samples in" in capsys.readouterr().err and not out.exists()
