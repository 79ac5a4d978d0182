"""Keyframe stage: an unknown focal length comes back exactly from exact points.

The scenes are the well-posed random key poses of ``test_keyframes`` seen by a
static camera whose pose is given and whose focal length is not
(``camera.focal_px`` null).  Step 2 alone leaves the focal length near its
first guess (1.1 x the image width, 28 % off here) and the poses 1.2 m off in
depth; the focal search over the full energy (``fit.refine_focal``) must find
both.  About 3 s.
"""

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))

from test_keyframes import capture_of, well_posed_scene  # noqa: E402

from solvers.formats import parse_capture  # noqa: E402
from solvers.keyframes.problem import build_problem  # noqa: E402
from solvers.keyframes.solve import focal_guess, solve_problem  # noqa: E402


@pytest.mark.parametrize("seed", [1, 3])
def test_exact_recovery_unknown_focal(seed):
    m, cam, kf = well_posed_scene(K=6, seed=seed)
    doc, truth = capture_of(m, cam, kf, extrinsics="static", known_focal=False, noise_px=0.0)
    problem = build_problem(parse_capture(doc))
    assert problem.focal is None and problem.annotation_sigma_px == 0.0
    f_true = float(cam.focal_px[0])
    assert abs(focal_guess(problem) / f_true - 1.0) > 0.2      # the first guess is far off
    sol = solve_problem(problem)
    assert abs(sol.focal[0] / f_true - 1.0) < 1e-3
    G = truth.points[[truth.index(f) for f in kf]]
    assert np.abs(sol.points - G).max() < 1e-3
    assert np.abs(sol.lengths - truth.lengths).max() < 1e-3
    assert sol.diagnostics["status"] == "converged"
    assert sol.diagnostics["iterations"]["focal_rounds"] >= 1


def test_noisy_points_keep_the_focal_prior():
    """With imprecise points the focal length is the prior's business: no search."""
    m, cam, kf = well_posed_scene(K=6, seed=1)
    doc, _ = capture_of(m, cam, kf, extrinsics="static", known_focal=False, noise_px=2.0, seed=0)
    problem = build_problem(parse_capture(doc))
    assert problem.annotation_sigma_px == 2.0
    sol = solve_problem(problem)
    assert "focal_rounds" not in sol.diagnostics["iterations"]
    # the flat profile leaves the focal length near its first guess
    assert abs(sol.focal[0] / focal_guess(problem) - 1.0) < 0.1
