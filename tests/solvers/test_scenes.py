"""Scene generator: procedural motions, cameras, projection, captures, video, loaders."""

import os

import numpy as np
import pytest

from solvers import names
from solvers.scenes import (GRAVITY, CameraTrack, Motion, check_in_view, contact_intervals,
                            load_bvh, load_deepmimic, look_at, make_capture, make_scene,
                            moving_camera, orbit_camera, pan_tilt_zoom_camera, procedural_jump,
                            procedural_walk, project, render_background, render_video, static_camera)
from solvers.scenes.capture_builder import bone_direction_labels
from solvers.skeleton import (DOF_LOWER, DOF_UPPER, default_bone_lengths, default_sole_heights,
                              forward_kinematics)

P = names.POINT_INDEX
B = names.BONE_INDEX
EVALDATA = os.environ.get("VIDEOMOCAP_EVALDATA",
                          os.path.join(os.path.dirname(__file__), "..", "..", "..", "shared", "evaldata"))
CMU = os.path.join(EVALDATA, "cmu_fairmotion", "01_01.bvh")
DEEPMIMIC = os.path.join(EVALDATA, "deepmimic")

try:
    from solvers.formats import parse_capture
except ImportError:  # the formats package is optional for these tests
    parse_capture = None


@pytest.fixture(scope="module")
def jump():
    return procedural_jump()


@pytest.fixture(scope="module")
def walk():
    return procedural_walk()


@pytest.fixture(scope="module")
def motions(jump, walk):
    return {"jump": jump, "walk": walk}


def fit_parabola(t, x):
    c = np.polyfit(t - t.mean(), x, 2)
    return c, np.abs(np.polyval(c, t - t.mean()) - x).max()


def validate(capture, base_dir="."):
    """Validate with the formats package when it exists; basic checks otherwise."""
    assert capture["format"] == "videomocap.capture/1"
    if parse_capture is not None:
        return parse_capture(capture, base_dir)
    return None


# ---------------------------------------------------------------------------
# procedural motions

def test_jump_flight_is_ballistic(jump):
    flight = jump.in_flight()
    runs = contact_intervals(flight, 0)
    assert len(runs) == 1
    a, b = runs[0]
    assert 0.3 <= (b - a + 2) / jump.fps <= 0.45          # between the contact frames
    assert 2.0 <= jump.duration <= 2.5
    t = jump.times[a:b + 1]
    c, resid = fit_parabola(t, jump.points[a:b + 1, P["pelvis"], 2])
    assert resid < 1e-9
    assert abs(-2 * c[0] - GRAVITY) < 1e-6
    # horizontal motion is uniform and every point follows the same parabola:
    # the body translates rigidly, so the centre of mass does too, whatever its masses
    for j in range(len(names.POINTS)):
        for k in (0, 1):
            ck, rk = fit_parabola(t, jump.points[a:b + 1, j, k])
            assert rk < 1e-9 and abs(ck[0]) < 1e-7
        cz, rz = fit_parabola(t, jump.points[a:b + 1, j, 2])
        assert rz < 1e-9 and abs(-2 * cz[0] - GRAVITY) < 1e-6
    assert np.abs(np.diff(jump.q[a:b + 1, 3:], axis=0)).max() < 1e-12   # frozen pose
    vz = jump.meta["takeoff_velocity"][2]
    assert vz == pytest.approx(0.5 * GRAVITY * (jump.meta["phases_s"]["landing"]
                                                - jump.meta["phases_s"]["takeoff"]))


def test_jump_centre_of_mass_follows_gravity(jump):
    try:
        from solvers.dynamics.model import body_parameters
        from solvers.dynamics.numpy_model import com_position
    except ImportError:
        pytest.skip("no dynamics model")
    com = com_position(jump.q, jump.lengths, body_parameters(jump.lengths, jump.mass_kg))
    a, b = contact_intervals(jump.in_flight(), 0)[0]
    c, resid = fit_parabola(jump.times[a:b + 1], com[a:b + 1, 2])
    assert resid < 1e-9 and abs(-2 * c[0] - GRAVITY) < 1e-6
    # before take-off the centre of mass is lowered and raised (countermovement)
    assert com[:a, 2].min() < com[0, 2] - 0.15


@pytest.mark.parametrize("name", ["jump", "walk"])
def test_soles_on_the_ground_and_stationary_in_contact(motions, name):
    m = motions[name]
    for p in names.FOOT_CONTACT_POINTS:
        x = m.point(p)
        h = m.sole_height(p)
        c = m.ground_contacts[p]
        assert c.any()
        assert np.abs(x[c, 2] - h).max() < 1e-9
        assert (x[:, 2] - h).min() > -1e-9            # never below the floor
        for first, last in m.contact_intervals(p):
            seg = x[first - m.frame_start:last - m.frame_start + 1]
            assert np.abs(seg - seg[0]).max() < 1e-9
    # the foot is flat when both of its points are down
    for side in ("L", "R"):
        both = m.ground_contacts[f"ankle.{side}"] & m.ground_contacts[f"toe.{side}"]
        assert both.any()
        assert m.sole_heights["ankle"] > m.sole_heights["toe"]


@pytest.mark.parametrize("name", ["jump", "walk"])
def test_exactly_representable_with_constant_lengths(motions, name):
    m = motions[name]
    assert np.abs(forward_kinematics(m.q, m.lengths) - m.points).max() < 1e-9
    assert np.abs(m.bone_lengths_per_frame() - m.lengths).max() < 1e-9
    assert np.all(m.q >= DOF_LOWER - 1e-9) and np.all(m.q <= DOF_UPPER + 1e-9)
    assert np.abs(np.diff(m.q[:, 3:], axis=0)).max() < 0.6      # no flips between frames
    for a, b in names.SYMMETRIC_PAIRS:
        assert m.lengths[B[a]] == pytest.approx(m.lengths[B[b]], abs=1e-12)
    assert np.allclose(m.lengths, default_bone_lengths(m.height_m))
    assert m.sole_heights == pytest.approx(default_sole_heights(m.height_m))


def test_jump_is_left_right_symmetric(jump):
    mirror = [P[names.mirror_name(p)] for p in names.POINTS]
    assert np.abs(jump.points[:, mirror] * [-1, 1, 1] - jump.points).max() < 1e-9
    assert np.array_equal(jump.ground_contacts["toe.L"], jump.ground_contacts["toe.R"])


def test_jump_phases(jump):
    z = jump.point("pelvis")[:, 2]
    ph = jump.meta["phases_s"]
    bottom = int(round(ph["bottom"] * jump.fps))
    assert z[bottom] < z[0] - 0.2                       # countermovement
    assert z.max() > z[0] + 0.1                         # flight apex above standing
    assert abs(z[-1] - z[0]) < 1e-9                     # recovered standing height
    head = jump.point("head")[:, 2]
    assert head[0] == pytest.approx(jump.height_m, abs=0.04)
    above = jump.point("wrist.L")[:, 2] - jump.point("shoulder.L")[:, 2]
    behind = jump.point("wrist.L")[:, 1] - jump.point("shoulder.L")[:, 1]     # the actor faces -y
    assert behind[bottom] > 0.3 and above.max() > 0.3          # arms swing back, then up
    # landing: the toes touch before the heels, the take-off leaves from the toes
    for side in ("L", "R"):
        toe = jump.contact_intervals(f"toe.{side}")
        ankle = jump.contact_intervals(f"ankle.{side}")
        assert toe[1][0] < ankle[1][0] and ankle[0][1] < toe[0][1]
    varied = procedural_jump(seed=3)
    assert varied.n_frames != jump.n_frames or not np.allclose(varied.points, jump.points)


def test_walk_gait(walk):
    c = walk.ground_contacts
    left = c["ankle.L"] | c["toe.L"]
    right = c["ankle.R"] | c["toe.R"]
    assert (left | right).all()                         # always a foot down
    assert (left & right).any() and (left & ~right).any() and (right & ~left).any()
    strikes = [a for side in ("L", "R") for a, _ in walk.contact_intervals(f"ankle.{side}") if a > 1]
    assert len(strikes) == 4
    pelvis = walk.point("pelvis")
    speed = (pelvis[-1, 0] - pelvis[0, 0]) / walk.duration
    assert speed == pytest.approx(1.2, rel=0.05)
    # arms swing opposite to each other
    wl = walk.point("wrist.L")[:, 0] - pelvis[:, 0]
    wr = walk.point("wrist.R")[:, 0] - pelvis[:, 0]
    assert np.corrcoef(wl, wr)[0, 1] < -0.5


def test_motion_validation():
    with pytest.raises(ValueError, match="points"):
        Motion("x", 30.0, np.zeros((5, 17, 3)), None, np.ones(17), {"ankle": 0.07, "toe": 0.02}, {})
    with pytest.raises(ValueError, match="ground_contacts"):
        Motion("x", 30.0, np.zeros((5, 18, 3)), None, np.ones(17), {"ankle": 0.07, "toe": 0.02},
               {"knee.L": np.zeros(5, bool)})
    with pytest.raises(ValueError, match="flight_s"):
        procedural_jump(flight_s=2.0)
    with pytest.raises(ValueError, match="steps"):
        procedural_walk(steps=0)


# ---------------------------------------------------------------------------
# projection and cameras

def test_projection_matches_hand_computed_pinhole():
    R = np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]])      # the spec's example camera
    cam = CameraTrack(1280, 720, [1450.0], [640.0, 360.0], R[None], [[0.0, 1.2, 4.5]])
    X = np.array([[[0.5, 0.2, 1.0], [0.0, -4.5, 1.2]]])
    uv = project(X, cam)
    # x_cam = (0.5, -1.0 + 1.2, 0.2 + 4.5) = (0.5, 0.2, 4.7)
    assert uv[0, 0] == pytest.approx([1450 * 0.5 / 4.7 + 640, 1450 * 0.2 / 4.7 + 360], abs=1e-9)
    assert np.isnan(uv[0, 1]).all()                           # the camera centre itself


def test_look_at_axes():
    R, t = look_at([0.0, -5.0, 1.5], [0.0, 0.0, 1.0])
    assert np.allclose(R @ R.T, np.eye(3)) and np.linalg.det(R) == pytest.approx(1.0)
    cam = CameraTrack(640, 360, [500.0], [320.0, 180.0], R[None], t[None])
    uv = project(np.array([[[0.0, 0.0, 1.0], [0.0, 0.0, 2.0], [1.0, 0.0, 1.0]]]), cam)[0]
    assert uv[0] == pytest.approx([320.0, 180.0])            # the target is at the centre
    assert uv[1, 1] < uv[0, 1]                                # up in the world is up in the image
    assert uv[2, 0] > uv[0, 0]                                # +x is to the right seen from -y


CAMERAS = {"static": static_camera, "pan_tilt_zoom": pan_tilt_zoom_camera,
           "moving": moving_camera, "orbit": orbit_camera}


@pytest.mark.parametrize("kind", list(CAMERAS))
@pytest.mark.parametrize("name", ["jump", "walk"])
def test_cameras_keep_every_point_in_view(motions, name, kind):
    m = motions[name]
    cam = CAMERAS[kind](m)
    assert cam.n_frames == m.n_frames
    z = (np.einsum("fij,fnj->fni", cam.R, m.points) + cam.t[:, None])[..., 2]
    uv = project(m.points, cam)
    assert z.min() > 0.5
    assert (uv[..., 0] >= 0).all() and (uv[..., 0] <= cam.width).all()
    assert (uv[..., 1] >= 0).all() and (uv[..., 1] <= cam.height).all()
    assert check_in_view(cam, m.points)[0]
    centers = cam.centers
    if kind == "static":
        assert cam.is_static and not cam.is_zooming
    elif kind == "pan_tilt_zoom":
        assert np.ptp(centers, axis=0).max() < 1e-9 and not cam.is_static
        assert cam.is_zooming
    else:
        assert np.ptp(centers, axis=0).max() > 0.2


def test_static_camera_options(jump):
    cam = static_camera(jump, distance=8.0)
    assert np.linalg.norm(cam.centers[0, :2] - jump.points[:, :, :2].reshape(-1, 2).mean(0)) \
        == pytest.approx(8.0, abs=0.3)
    assert check_in_view(cam, jump.points, 0.07)[0]
    front = static_camera(jump, azimuth_deg=0.0)
    side = static_camera(jump, azimuth_deg=90.0)
    # the actor faces -y: a frontal camera stands at -y, a left-side camera at +x
    assert front.centers[0, 1] < -2 and side.centers[0, 0] > 2
    with pytest.raises(ValueError, match="distance"):
        static_camera(jump, distance=5.0, focal_px=5000.0)


# ---------------------------------------------------------------------------
# captures

@pytest.mark.parametrize("camera", ["static_unknown", "static_known", "moving", "pan_tilt_zoom", "orbit"])
@pytest.mark.parametrize("name", ["jump", "walk"])
def test_scene_captures_validate(motions, name, camera):
    scene = make_scene(motions[name], camera, noise_px=0.0, keyframes=4)
    cap, gt = scene.capture, scene.ground_truth
    validate(cap)
    m = scene.motion
    actor = cap["actors"][0]
    kf = actor["keyframes"]
    assert kf[0] == 1 and kf[-1] == m.frame_end and len(kf) == 4
    assert cap["video"]["frame_start"] == 1 and cap["video"]["frame_end"] == m.n_frames
    obs = actor["observations"]
    assert len(obs) == 18 * 4 and all(o["source"] == "key" for o in obs)
    for o in obs:
        assert o["uv"] == pytest.approx(gt.uv[o["frame"] - 1, P[o["point"]]].tolist(), abs=1e-9)
    assert actor["track_points"] == list(names.POINTS)
    # contacts: one entry per continuous ground-truth interval
    n_intervals = sum(len(m.contact_intervals(p)) for p in names.FOOT_CONTACT_POINTS)
    assert len(actor["contacts"]) == n_intervals
    for c in actor["contacts"]:
        mask = m.ground_contacts[c["point"]]
        assert mask[c["start"] - 1:c["end"]].all()
    camdoc = cap["camera"]
    if camera == "static_unknown":
        assert camdoc["focal_px"] is None and camdoc["extrinsics"] is None
    elif camera == "static_known":
        assert list(camdoc["extrinsics"]) == ["static"] and camdoc["focal_px"] == gt.camera.focal_px[0]
    else:
        ext = camdoc["extrinsics"]
        assert len(ext) == m.n_frames
        i = m.n_frames // 2
        assert np.allclose(ext[str(i + 1)]["R"], gt.camera.R[i]) and np.allclose(ext[str(i + 1)]["t"], gt.camera.t[i])
        if camera == "pan_tilt_zoom":
            assert len(camdoc["focal_px_per_frame"]) == m.n_frames


def test_bone_directions_follow_depth(jump):
    cam = static_camera(jump, azimuth_deg=60.0)
    cap, gt = make_capture(jump, cam, keyframes=[1, 20, 40, 74], extrinsics="static")
    dirs = cap["actors"][0]["bone_directions"]
    assert set(dirs) == {"1", "20", "40", "74"}
    for key, per_bone in dirs.items():
        d = gt.depth[int(key) - 1]
        assert len(per_bone) == 17
        for bone, label in per_bone.items():
            a, b = names.BONE_ENDS[bone]
            dz = d[P[b]] - d[P[a]]
            expected = "parallel" if abs(dz) < 0.02 else ("parent_closer" if dz > 0 else "child_closer")
            assert label == expected
    labels = bone_direction_labels(np.array([0.0] * 18))
    assert set(labels) == {"parallel"}
    half, _ = make_capture(jump, cam, keyframes=3, bone_direction_fraction=0.5, extrinsics="static")
    assert all(len(v) in (8, 9) for v in half["actors"][0]["bone_directions"].values())
    validate(half)


def test_capture_noise_occlusion_and_tracks(walk):
    cam = static_camera(walk)
    cap, gt = make_capture(walk, cam, keyframes=12, noise_px=2.0, occlusion=0.1, seed=4,
                           extrinsics="static", track_noise_px=0.0)
    validate(cap)
    obs = cap["actors"][0]["observations"]
    key = [o for o in obs if o["source"] == "key"]
    track = [o for o in obs if o["source"] == "track"]
    assert 0.8 * 18 * 12 < len(key) < 0.97 * 18 * 12            # about 10 % left out
    err = np.array([np.subtract(o["uv"], gt.uv[o["frame"] - 1, P[o["point"]]]) for o in key])
    assert err.std() == pytest.approx(2.0, rel=0.2)
    keyframes = set(cap["actors"][0]["keyframes"])
    assert track and not {o["frame"] for o in track} & keyframes
    assert all(gt.visible[o["frame"] - 1, P[o["point"]]] for o in track)
    again, _ = make_capture(walk, cam, keyframes=12, noise_px=2.0, occlusion=0.1, seed=4,
                            extrinsics="static", track_noise_px=0.0)
    assert again == cap                                           # reproducible


def test_self_occlusion_in_a_side_view(jump):
    cam = static_camera(jump, azimuth_deg=90.0)                   # seen from the actor's left
    _, gt = make_capture(jump, cam, extrinsics="static")
    assert gt.visible[0, P["knee.L"]] and gt.visible[0, P["ankle.L"]]
    assert not gt.visible[0, P["knee.R"]] and not gt.visible[0, P["ankle.R"]]
    cap, _ = make_capture(jump, cam, keyframes=[1, 74], extrinsics="static", drop_hidden=True)
    seen = {(o["frame"], o["point"]) for o in cap["actors"][0]["observations"]}
    assert (1, "knee.L") in seen and (1, "knee.R") not in seen


def test_capture_bad_input(jump, walk):
    moving = moving_camera(jump)
    with pytest.raises(ValueError, match="extrinsics"):
        make_capture(jump, moving, extrinsics="static")
    with pytest.raises(ValueError, match="known_focal"):
        make_capture(walk, pan_tilt_zoom_camera(walk), known_focal=False)
    with pytest.raises(ValueError, match="keyframes"):
        make_capture(jump, moving, keyframes=[1, 500])
    with pytest.raises(ValueError, match="camera"):
        make_capture(jump, static_camera(walk))
    with pytest.raises(ValueError, match="track_points"):
        make_capture(jump, moving, track_points=["knee"])


def test_keyframes_every_step_keep_a_frame_between_the_last_two(jump):
    from solvers.scenes import keyframes_every
    first, last = jump.frame_start, jump.frame_end
    for step in (2, 5, 6, 12):
        k = keyframes_every(jump, step)
        assert k[0] == first and k[-1] == last
        gaps = np.diff(k)
        assert (gaps[:-1] == step).all() and 2 <= gaps[-1] <= step + 1
    with pytest.raises(ValueError, match="step"):
        keyframes_every(jump, 1)


# ---------------------------------------------------------------------------
# video

def test_video_reopens_and_shows_the_limbs(jump, tmp_path):
    import cv2
    clip = jump.subclip(30, 41)                                  # take-off: fast limbs
    cam = static_camera(clip)
    path = render_video(clip, cam, str(tmp_path / "clip.mp4"))
    cap = cv2.VideoCapture(path)
    frames = []
    while True:
        ok, img = cap.read()
        if not ok:
            break
        frames.append(img)
    cap.release()
    assert len(frames) == clip.n_frames
    assert frames[0].shape == (cam.height, cam.width, 3)
    bg = render_background(clip, cam, 0).astype(int)
    uv = project(clip.points, cam)
    differ = []
    for i, img in enumerate(frames):
        for a, b in names.BONE_ENDS.values():
            u, v = (0.5 * (uv[i, P[a]] + uv[i, P[b]])).astype(int)
            differ.append(np.abs(img[v, u].astype(int) - bg[v, u]).sum() > 40)
        # far from the body the set is unchanged (up to codec and sensor noise)
        assert np.abs(img[5, 5].astype(int) - bg[5, 5]).sum() < 40
    assert np.mean(differ) > 0.9


def test_make_scene_writes_capture_and_video(jump, tmp_path):
    import cv2
    clip = jump.subclip(1, 12)
    scene = make_scene(clip, "static_known", noise_px=1.0, keyframes=3, out_dir=tmp_path / "scene")
    assert os.path.basename(scene.capture_path) == "capture.json"
    assert scene.capture["video"]["path"] == os.path.basename(scene.video_path)
    assert not [f for f in os.listdir(tmp_path / "scene") if f.endswith(".tmp")]
    cap = cv2.VideoCapture(scene.video_path)
    assert int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == 12
    cap.release()
    try:
        from solvers.formats import load_capture, validate_video
    except ImportError:
        return
    loaded = load_capture(scene.capture_path)
    assert validate_video(loaded) == 12
    assert loaded.camera.focal_px == pytest.approx(scene.camera.focal_px[0])


# ---------------------------------------------------------------------------
# recorded data (skipped without shared/evaldata)

def _handed(m):
    left = m.point("hip.L") - m.point("hip.R")
    forward = np.cross(left, [0.0, 0.0, 1.0])
    toes = m.point("toe.L") - m.point("ankle.L")
    return np.mean(np.einsum("fi,fi->f", forward[:, :2], toes[:, :2]))


def test_cmu_bvh_loader():
    if not os.path.exists(CMU):
        pytest.skip("shared/evaldata is absent")
    m = load_bvh(CMU, fps=30)
    assert m.fps == 30 and 600 < m.n_frames < 700 and m.q is None
    assert 1.5 <= m.height_m <= 2.0
    assert 0.35 <= m.lengths[B["femur.L"]] <= 0.5
    assert m.bone_lengths_per_frame().std(axis=0).max() < 0.01
    flights = contact_intervals(m.in_flight(), 0)
    assert 8 <= len(flights) <= 12
    assert all(0.2 <= (b - a + 1) / m.fps <= 0.5 for a, b in flights)
    assert all(m.ground_contacts[p][0] for p in names.FOOT_CONTACT_POINTS)
    assert _handed(m) > 0                                         # right-handed, toes forward
    head = m.point("head")[:, 2]
    assert 1.3 < np.median(head) < 2.0
    rigid = m.rigidified()
    assert np.abs(rigid.bone_lengths_per_frame() - rigid.lengths).max() < 1e-9
    assert np.abs(forward_kinematics(rigid.q, rigid.lengths) - rigid.points).max() < 1e-9
    assert np.abs(rigid.points - m.points).max() < 0.05


@pytest.mark.parametrize("clip", ["jump", "walk"])
def test_deepmimic_loader(clip):
    path = os.path.join(DEEPMIMIC, f"humanoid3d_{clip}.txt")
    if not os.path.exists(path):
        pytest.skip("shared/evaldata is absent")
    m = load_deepmimic(path)
    assert 1.5 <= m.height_m <= 2.0
    assert 0.35 <= m.lengths[B["femur.L"]] <= 0.5
    assert m.mass_kg == pytest.approx(45.0)
    assert m.bone_lengths_per_frame().std(axis=0).max() < 0.01
    assert _handed(m) > 0
    flights = contact_intervals(m.in_flight(), 0)
    if clip == "jump":
        assert m.fps == pytest.approx(60.0, rel=1e-3)
        assert len(flights) == 1 and 0.3 <= (flights[0][1] - flights[0][0] + 1) / m.fps <= 0.65
        assert all(m.ground_contacts[p][0] for p in names.FOOT_CONTACT_POINTS)
    else:
        assert not flights
    cam = static_camera(m)
    cap, _ = make_capture(m, cam, extrinsics="static")
    validate(cap)


def test_bvh_points_of_single_frames_match_the_loader():
    """``bvh_points`` is the loader's mapping, usable on frames that are not one motion."""
    if not os.path.exists(CMU):
        pytest.skip("shared/evaldata is absent")
    from solvers.scenes.evaldata import BvhError, bvh_points, parse_bvh_text
    text = open(CMU).read()
    joints, frame_time, data = parse_bvh_text(text, CMU)
    assert frame_time == pytest.approx(1 / 120, rel=1e-3) and data.shape[1] == 96
    P, tips = bvh_points(joints, data[[500, 9, 1500]])
    m = load_bvh(CMU)
    drop = m.meta["dropped_leading_frames"]
    # the loader's points are these with the floor moved under the lowest sole: one
    # translation for the whole clip, nothing else
    d = P[[0, 2]] - m.points[[500 - drop, 1500 - drop]]
    assert np.abs(d - d[0, 0]).max() < 1e-9
    assert set(tips) == {"toe.L", "toe.R"}
    with pytest.raises(BvhError, match="mine.bvh: missing joints"):
        bvh_points([j for j in joints if j["name"] != "LeftForeArm"], data[:1], source="mine.bvh")


def test_contacts_above_the_stance_level_end_where_the_heel_lifts():
    # One heel at 30 fps: standing 0.6 cm above the floor for 20 frames, then
    # lifting 0.35 cm a frame (0.1 m/s, slow enough to count by speed); the
    # other foot points high in the air.  Measured from the floor, a tolerance
    # under the stance's 0.6 cm drops the whole stance, and 1.5 cm would end it
    # where the heel has risen 0.9 cm; measured from the stance, 1.5 cm ends it
    # where the heel has risen 1.5 cm.
    from solvers.scenes import detect_ground_contacts
    sole = {"ankle": 0.075, "toe": 0.02}
    F = 40
    pts = np.zeros((F, len(names.POINTS), 3))
    pts[..., 2] = 1.0
    z = np.full(F, 0.006)
    z[20:] = 0.006 + 0.0035 * np.arange(1, F - 19)
    pts[:, P["ankle.L"], 2] = sole["ankle"] + z
    loose = detect_ground_contacts(pts, 30.0, sole)["ankle.L"]
    floor = detect_ground_contacts(pts, 30.0, sole, height_tol_m=0.005)["ankle.L"]
    stance = detect_ground_contacts(pts, 30.0, sole, height_tol_m=0.015, above_stance=True)["ankle.L"]
    # the default 5 cm holds the heel while it rises 4.2 cm: 12 frames of lifting
    assert np.flatnonzero(loose).max() == 20 + 11
    assert not floor.any()
    # the stance level is the median gap over the frames within 5 cm and slow:
    # 0.6 cm (20 standing frames against 12 lifting ones)
    on = np.flatnonzero(stance)
    assert on.min() == 0 and on.max() == 20 + 3       # risen 1.4 cm; 1.75 cm at the next frame
    assert not detect_ground_contacts(pts, 30.0, sole, height_tol_m=0.015, above_stance=True)["toe.L"].any()


def test_a_hand_resting_on_the_floor_is_a_contact_and_a_hand_sweeping_past_is_not():
    from solvers.scenes import detect_hand_contacts
    F = 40
    pts = np.zeros((F, len(names.POINTS), 3))
    pts[..., 2] = 1.0
    pts[:, P["wrist.L"], 2] = np.r_[np.linspace(1.0, 0.05, 10), np.full(10, 0.05), np.linspace(0.05, 1.0, 20)]
    pts[:, P["wrist.R"], 2] = 0.05                        # low all along, but sweeping at 3 m/s
    pts[:, P["wrist.R"], 0] = 0.1 * np.arange(F)
    hands = detect_hand_contacts(pts, 30.0)
    on = np.flatnonzero(hands["wrist.L"])
    assert on.min() >= 9 and on.max() <= 20 and len(on) >= 10
    assert not hands["wrist.R"].any()
    pts[10:12, P["wrist.R"], 0] = pts[9, P["wrist.R"], 0]   # a pause of one frame: under 0.05 s
    assert not detect_hand_contacts(pts, 30.0)["wrist.R"].any()
    assert np.flatnonzero(detect_hand_contacts(pts, 30.0, min_duration_s=0.0)["wrist.R"]).tolist() == [10]
    with pytest.raises(ValueError, match="points"):
        detect_hand_contacts(pts[:, :5], 30.0)


def test_the_flat_floor_is_where_the_feet_stand_not_under_a_dip():
    # Both feet flat 0.6 cm above their soles, the left one dipping 1.5 cm for
    # ten frames (markers slipping): "lowest" puts the floor under the dip,
    # "flat" where the feet stand.  An unknown floor mode is refused.
    from solvers.scenes.evaldata import _level_floor
    sole = {"ankle": 0.075, "toe": 0.02}
    F = 60
    pts = np.zeros((F, len(names.POINTS), 3))
    pts[..., 2] = 1.0
    for side in ("L", "R"):
        pts[:, P[f"ankle.{side}"], 2] = sole["ankle"] + 0.006
        pts[:, P[f"toe.{side}"], 2] = sole["toe"] + 0.006
    pts[30:40, P["ankle.L"], 2] -= 0.015
    pts[30:40, P["toe.L"], 2] -= 0.015
    _, lowest, _ = _level_floor(pts, sole, 30.0)
    out, flat, _ = _level_floor(pts, sole, 30.0, floor="flat")
    assert lowest == pytest.approx(-0.009, abs=1e-4)
    assert flat == pytest.approx(0.006, abs=1e-4)
    assert out[0, P["toe.R"], 2] == pytest.approx(sole["toe"], abs=1e-4)
    with pytest.raises(ValueError, match="floor"):
        _level_floor(pts, sole, 30.0, floor="median")
