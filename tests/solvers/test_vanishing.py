"""The focal length of a static camera from scene lines (``solvers.keyframes.vanishing``).

Lines of a floor grid are projected through cameras built here (the project's
``CameraTrack`` and ``project``), so the vanishing points are the camera's own.
"""

import numpy as np
import pytest

from solvers.keyframes.camera import static_rotation
from solvers.keyframes.vanishing import MIN_LINE_PX, POOR_REL_STD, focal_from_lines, up_tilt_roll
from solvers.scenes.cameras import CameraTrack
from solvers.scenes.projection import project


def _camera(focal=1280.0, aim_m=0.5, yaw_deg=30.0, distance_m=5.0, height_m=1.2,
            size=(1280, 720), principal=None):
    """A camera ``height_m`` above the floor looking at the point ``aim_m`` above the floor
    grid's centre ``(0, 5, 0)`` from ``distance_m`` away in the direction ``yaw_deg`` (Z up)."""
    y = np.deg2rad(yaw_deg)
    target = np.array([0.0, 5.0, aim_m])
    eye = np.array([0.0, 5.0, height_m]) - distance_m * np.array([np.sin(y), np.cos(y), 0.0])
    fwd = (target - eye) / np.linalg.norm(target - eye)
    right = np.cross(fwd, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    down = np.cross(fwd, right)
    R = np.stack([right, down, fwd])
    pp = np.array(size, float) / 2 if principal is None else np.asarray(principal, float)
    return CameraTrack(size[0], size[1], np.array([focal]), pp, R[None], (-R @ eye)[None], "static")


def _floor_lines(camera, xs=(-1.0, 1.0), ys=(4.0, 6.0), span=((3.5, 6.5), (-1.5, 1.5))):
    """Lines along world y at each x (direction A) and along world x at each y (B), (n, 2, 2) px,
    all inside the image."""
    a = [[[x, span[0][0], 0.0], [x, span[0][1], 0.0]] for x in xs]
    b = [[[span[1][0], y, 0.0], [span[1][1], y, 0.0]] for y in ys]
    pa = project(np.array(a)[None], camera)[0]
    pb = project(np.array(b)[None], camera)[0]
    both = np.concatenate([pa, pb]).reshape(-1, 2)
    assert np.all((both >= 0) & (both <= [camera.width, camera.height])), "a line leaves the image"
    return pa, pb


@pytest.mark.parametrize("focal, aim, yaw, distance, status", [
    (1280.0, 0.5, 30.0, 5.0, "ok"), (700.0, 0.2, 50.0, 3.5, "ok"),
    # a long lens on a 3 m patch of floor 9 m away: exact, but 1 px would move it 12 %
    (2400.0, 0.0, 20.0, 9.0, "poor")])
def test_exact_lines_give_the_focal_length(focal, aim, yaw, distance, status):
    cam = _camera(focal, aim, yaw, distance, principal=(652.0, 351.0))
    a, b = _floor_lines(cam)
    r = focal_from_lines(a, b, cam.principal_px)
    assert r.status == status, r.message
    assert (r.rel_std > POOR_REL_STD) == (status == "poor")
    assert r.focal_px == pytest.approx(focal, rel=1e-9)
    assert max(r.line_residuals_px[0] + r.line_residuals_px[1]) < 1e-6
    # floor lines are horizontal: their plane's normal is the world's up
    assert r.up_camera == pytest.approx(cam.R[0] @ [0.0, 0.0, 1.0], abs=1e-9)
    # each vanishing point is the world direction's image
    for vp, d in zip(r.vanishing_points, ([0.0, 1.0, 0.0], [1.0, 0.0, 0.0])):
        ray = cam.R[0] @ np.array(d)
        expect = focal * ray[:2] / ray[2] + cam.principal_px
        assert vp[:2] / vp[2] == pytest.approx(expect, rel=1e-9)


def test_more_lines_and_the_stated_uncertainty_match_the_noise():
    """Endpoints moved by 2 px: the spread of the estimates is the reported rel_std."""
    cam = _camera(1280.0, 0.5, 30.0)
    a, b = _floor_lines(cam, xs=(-1.0, -0.33, 0.33, 1.0), ys=(4.0, 4.67, 5.33, 6.0))
    rng = np.random.default_rng(3)
    est, stds, up_dirs, up_stds = [], [], [], []
    for _ in range(300):
        r = focal_from_lines(a + rng.normal(0, 2.0, a.shape), b + rng.normal(0, 2.0, b.shape),
                             cam.principal_px, sigma_px=2.0)
        assert r.focal_px is not None
        est.append(r.focal_px)
        stds.append(r.rel_std)
        up_dirs.append(r.up_camera)
        up_stds.append(r.up_std_deg)
    rel = np.array(est) / 1280.0 - 1.0
    assert abs(np.mean(rel)) < 0.01
    assert 0.7 < np.std(rel) / np.median(stds) < 1.4
    ups = np.array(up_dirs)
    true_up = cam.R[0] @ [0.0, 0.0, 1.0]
    angles = np.degrees(np.arccos(np.clip(ups @ true_up, -1.0, 1.0)))
    # the angle of a 2D isotropic error is Rayleigh: its rms is sqrt(2) sigma per axis;
    # up_std_deg is the total (both axes), so rms(angle) ~ up_std_deg
    assert 0.7 < np.sqrt(np.mean(angles ** 2)) / np.median(up_stds) < 1.4
    # the outer two lines alone: a larger uncertainty
    a2, b2 = _floor_lines(cam)
    assert focal_from_lines(a2, b2, cam.principal_px, sigma_px=2.0).rel_std > 1.05 * np.median(stds)


def test_lines_parallel_in_the_image_fail_and_say_which():
    cam = _camera(1280.0, 0.5, 0.0)            # the crosswise edges run straight across the view
    a, b = _floor_lines(cam)
    r = focal_from_lines(a, b, cam.principal_px)
    assert r.status == "failed" and r.focal_px is None
    assert "direction 2 are parallel in the image" in r.message
    # with noise they meet far away: a poor, not a trusted, result
    rng = np.random.default_rng(0)
    r = focal_from_lines(a + rng.normal(0, 1.0, a.shape), b + rng.normal(0, 1.0, b.shape),
                         cam.principal_px)
    assert r.status in ("poor", "failed")
    assert r.status == "failed" or r.rel_std > POOR_REL_STD


def test_directions_that_are_not_perpendicular_fail():
    cam = _camera(1280.0, 0.5, 30.0)
    a, _ = _floor_lines(cam)
    # lines along a direction 20 degrees off A: both vanishing points on one side
    d = np.array([np.sin(np.deg2rad(20)), np.cos(np.deg2rad(20)), 0.0])
    starts = np.array([[-1.0, 3.5, 0.0], [1.0, 3.5, 0.0]])
    b = project(np.stack([starts, starts + 3.0 * d], axis=1)[None], cam)[0]
    r = focal_from_lines(a, b, cam.principal_px)
    assert r.status == "failed"
    assert "not perpendicular" in r.message


@pytest.mark.parametrize("lines_1, field, words", [
    (np.zeros((2, 3, 2)), "lines_1", "shape (n, 2, 2)"),
    (np.array([[[0.0, 0.0], [100.0, 50.0]]]), "lines_1", "at least 2 lines"),
    (np.array([[[0.0, 0.0], [100.0, 50.0]], [[5.0, 5.0], [5.0 + MIN_LINE_PX / 2, 5.0]]]),
     "lines_1", "line 2 is"),
    (np.array([[[0.0, np.nan], [100.0, 50.0]], [[5.0, 5.0], [50.0, 90.0]]]), "lines_1", "finite"),
])
def test_bad_lines_are_refused_naming_the_field(lines_1, field, words):
    cam = _camera()
    _, b = _floor_lines(cam)
    with pytest.raises(ValueError, match=field) as err:
        focal_from_lines(lines_1, b, cam.principal_px)
    assert words in str(err.value)


def test_bad_principal_point_and_sigma_are_refused():
    cam = _camera()
    a, b = _floor_lines(cam)
    with pytest.raises(ValueError, match="principal_px"):
        focal_from_lines(a, b, (640.0,))
    with pytest.raises(ValueError, match="sigma_px"):
        focal_from_lines(a, b, cam.principal_px, sigma_px=0.0)


def test_up_tilt_roll_inverts_the_static_camera_model():
    rng = np.random.default_rng(5)
    for tilt, roll in rng.uniform([-0.6, -0.3], [0.8, 0.3], (20, 2)):
        up = static_rotation(tilt, roll) @ [0.0, 0.0, 1.0]
        assert up_tilt_roll(3.0 * up) == pytest.approx((tilt, roll), abs=1e-12)
    with pytest.raises(ValueError, match="up_camera"):
        up_tilt_roll([0.0, 0.0, 0.0])


def test_a_line_along_another_direction_is_named():
    """A line of direction A drawn along B by mistake: named among four, suspected among three."""
    cam = _camera(1280.0, 0.5, 30.0)
    a, b = _floor_lines(cam, xs=(-1.0, -0.33, 0.33, 1.0), ys=(4.0, 5.0, 6.0))
    r = focal_from_lines(a, b, cam.principal_px)
    assert r.status == "ok" and r.misfits == []
    wrong = a.copy()
    wrong[2] = b[1]
    r = focal_from_lines(wrong, b, cam.principal_px)
    assert r.status == "poor"
    assert [(d, i) for d, i, _ in r.misfits] == [(0, 2)]
    assert "line 3 of direction 1 is" in r.message and "check that it runs along that direction" in r.message
    names = (["A1", "A2", "A3", "A4"], ["B1", "B2", "B3"])
    assert "A3 is" in focal_from_lines(wrong, b, cam.principal_px, line_names=names).message
    r = focal_from_lines(wrong[1:], b, cam.principal_px, line_names=(names[0][1:], names[1]))
    assert r.status == "poor" and [(d, i) for d, i, _ in r.misfits] == [(0, None)]
    assert "A2, A3, A4 do not meet at one point" in r.message
    with pytest.raises(ValueError, match="line_names"):
        focal_from_lines(a, b, cam.principal_px, line_names=(["A1"], ["B1"]))
    # noise alone (1 px on 1 px stated) names nothing
    rng = np.random.default_rng(1)
    for _ in range(20):
        r = focal_from_lines(a + rng.normal(0, 1.0, a.shape), b + rng.normal(0, 1.0, b.shape), cam.principal_px)
        assert r.misfits == []
