"""2D multi-joint tracking between keyframes (solvers.tracking, paper §5.1 / appendix A).

The core is exercised on small synthetic videos drawn here with numpy (a
textured two-bone arm swinging over a textured background, a textured disc
for a lone point); the stage end to end on a scene from ``solvers.scenes``
(textured capsule body, motion blur) and through ``python -m solvers track``.
"""

import dataclasses
import json
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from solvers.formats import DocumentError, Observations, load_capture, parse_capture, save_capture
from solvers.log import Log
from solvers.names import POINT_INDEX
from solvers.tracking.features import (DEFAULT_BINS, HistogramBins, disc_histograms,
                                       ellipse_histograms, quantize)
from solvers.tracking.model import build_model, region_sizes
from solvers.tracking.objective import SegmentProblem
from solvers.tracking.occlusion import point_confidence
from solvers.tracking.pipeline import segments_to_track, stale_segments, track_capture
from solvers.tracking.segment import TrackOptions, _strides, _templates, track_segment
from solvers.tracking.video import read_frames

REPO = Path(__file__).resolve().parents[2]
M = DEFAULT_BINS.count


# ----------------------------------------------------------------- synthetic video
def _noise(rng, h, w, scale):
    small = rng.random((h // scale + 2, w // scale + 2, 3))
    return cv2.resize(small, (w, h), interpolation=cv2.INTER_CUBIC)[:h, :w]


def _background(rng, h, w):
    img = 70 + 90 * _noise(rng, h, w, 12)
    img[..., 1] += 30          # greenish grey
    return img


def _draw_capsule(img, a, b, r, colour, period, phase=0.0):
    """A capsule from a to b, striped along its axis (the stripes move with it)."""
    h, w = img.shape[:2]
    yy, xx = np.mgrid[0:h, 0:w] + 0.5
    e = b - a
    L = np.hypot(*e)
    d = e / L
    n = np.array([-d[1], d[0]])
    qx, qy = xx - a[0], yy - a[1]
    s = qx * d[0] + qy * d[1]
    t = qx * n[0] + qy * n[1]
    dist = np.hypot(s - np.clip(s, 0, L), t)
    inside = dist < r
    stripes = 0.65 + 0.35 * np.sin(2 * np.pi * s / period + phase)
    shade = 1.0 - 0.35 * (t / r) ** 2
    img[inside] = (np.asarray(colour, float)[None] * (stripes * shade)[inside, None])


def _draw_disc(img, c, r, colour):
    h, w = img.shape[:2]
    yy, xx = np.mgrid[0:h, 0:w] + 0.5
    q2 = (xx - c[0]) ** 2 + (yy - c[1]) ** 2
    inside = q2 < r * r
    checker = 0.7 + 0.3 * (((xx - c[0]) // 4 + (yy - c[1]) // 4) % 2)
    img[inside] = np.asarray(colour, float)[None] * checker[inside, None]


ARM = ("shoulder.L", "elbow.L", "wrist.L", "head")


def arm_video(n=17, seed=0, size=(240, 180), occluder=None):
    """Frames (BGR uint8) and true positions (n, 4, 2) of a swinging arm and a head.

    The shoulder drifts, the upper arm and forearm swing with accelerating
    angles (so linear interpolation between the first and last frame is far
    off), the head bobs.  ``occluder``: (frames, (x, y), half-width) of a
    vertical textured bar drawn over everything at those frames.
    """
    rng = np.random.default_rng(seed)
    w, h = size
    bg = _background(rng, h, w)
    t = np.arange(n) / (n - 1)
    shoulder = np.stack([100 + 10 * t, 50 + 4 * t], axis=1)
    th1 = np.radians(20 + 90 * t ** 2)            # from the downward vertical
    th2 = np.radians(10 + 90 * np.sin(np.pi * t))
    L1, L2 = 52.0, 46.0
    elbow = shoulder + L1 * np.stack([np.sin(th1), np.cos(th1)], axis=1)
    wrist = elbow + L2 * np.stack([np.sin(th1 + th2), np.cos(th1 + th2)], axis=1)
    head = np.stack([60 - 6 * t, 30 + 5 * np.sin(2 * np.pi * t)], axis=1)
    frames = []
    for k in range(n):
        img = bg.copy()
        _draw_disc(img, head[k], 14, (60, 200, 230))
        _draw_capsule(img, shoulder[k], elbow[k], 9, (40, 60, 220), 7.0)
        _draw_capsule(img, elbow[k], wrist[k], 7, (220, 120, 40), 5.0)
        if occluder is not None and k in occluder[0]:
            (ox, oy), half = occluder[1], occluder[2]
            x0, x1 = int(ox - half), int(ox + half)
            img[:, max(x0, 0):x1] = 255 * _noise(rng, h, w, 3)[:, max(x0, 0):x1]
        img += rng.normal(0, 2.0, img.shape)
        frames.append(np.clip(img, 0, 255).astype(np.uint8))
    truth = np.stack([shoulder, elbow, wrist, head], axis=1)
    return frames, truth


@pytest.fixture(scope="module")
def arm():
    return arm_video()


def _track(frames, truth, constraints=None, options=TrackOptions()):
    model = build_model(ARM)
    Q = quantize(frames)
    gray = [cv2.cvtColor(f, cv2.COLOR_BGR2GRAY) for f in frames]
    return model, track_segment(Q, model, truth[0], truth[-1], constraints, options, gray=gray)


# ----------------------------------------------------------------- features
def test_quantize_separates_hues_and_puts_greys_in_value_bins():
    img = np.zeros((4, 4, 3), np.uint8)
    img[0] = (0, 0, 255)        # red (BGR)
    img[1] = (255, 0, 0)        # blue
    img[2] = (128, 128, 128)    # grey: achromatic
    img[3] = (250, 250, 250)    # white: achromatic, brighter
    q = quantize([img])[0]
    chroma = DEFAULT_BINS.hue * DEFAULT_BINS.saturation * DEFAULT_BINS.value
    assert q[0, 0] != q[1, 0] and q[0, 0] < chroma and q[1, 0] < chroma
    assert q[2, 0] >= chroma and q[3, 0] >= chroma and q[3, 0] > q[2, 0]
    assert q.max() < DEFAULT_BINS.count
    with pytest.raises(ValueError, match="255"):
        quantize([img], HistogramBins(hue=32, saturation=4, value=4))


def _fd(fun, x, h=1e-6):
    out = []
    for j in range(x.shape[1]):
        xp, xm = x.copy(), x.copy()
        xp[:, j] += h
        xm[:, j] -= h
        out.append((fun(xp) - fun(xm)) / (2 * h))
    return np.stack(out, axis=-1)


def test_ellipse_histogram_jacobian_matches_finite_differences(arm):
    Q = quantize(arm[0][:1])
    x = np.array([[80.3, 60.7, 120.1, 95.2], [150.0, 40.0, 151.0, 100.0]])
    hh = np.array([9.0, 6.0])
    stride = np.array([1, 2])

    def hist(x):
        return ellipse_histograms(Q, [0, 0], x[:, :2], x[:, 2:], hh, M, 0.55, stride,
                                  jacobian=False)[0]

    p, dp = ellipse_histograms(Q, [0, 0], x[:, :2], x[:, 2:], hh, M, 0.55, stride)
    np.testing.assert_allclose(p.sum(axis=1), 1.0)
    np.testing.assert_allclose(dp, _fd(hist, x), atol=1e-8)
    assert np.abs(dp).max() > 1e-3          # the test means something


def test_disc_histogram_jacobian_matches_finite_differences(arm):
    Q = quantize(arm[0][:1])
    c = np.array([[70.2, 31.9], [100.3, 90.6]])   # no pixel exactly on a rim: FD would straddle the kink

    def hist(c):
        return disc_histograms(Q, [0, 0], c, [14.0, 9.0], M, [2, 1], jacobian=False)[0]

    p, dp = disc_histograms(Q, [0, 0], c, [14.0, 9.0], M, [2, 1])
    np.testing.assert_allclose(dp, _fd(hist, c), atol=1e-8)
    assert np.abs(dp).max() > 1e-3


def test_region_outside_the_image_has_a_uniform_histogram(arm):
    Q = quantize(arm[0][:1])
    p, dp = ellipse_histograms(Q, [0], [[-200.0, -200.0]], [[-150.0, -180.0]], [8.0], M)
    np.testing.assert_allclose(p, 1.0 / M)
    assert np.all(dp == 0)


# ----------------------------------------------------------------- objective
def _problem(frames, truth, free_override=None, motion=False):
    model = build_model(ARM)
    T = len(frames) - 1
    Q = quantize(frames)
    hh, rr = region_sizes(model, truth[0], Q.shape[1], 1.0, 1.3)
    HH, RR = np.tile(hh, (T + 1, 1)), np.tile(rr, (T + 1, 1))
    st = _strides(model, truth[0], truth[-1], HH, RR, 0.5, 100)
    tem = np.stack([_templates(Q, model, truth[0], 0, hh, rr, st, 0.5, M),
                    _templates(Q, model, truth[-1], T, hh, rr, st, 0.5, M)])
    free = np.ones(truth.shape[:2], bool)
    free[0] = free[-1] = False
    if free_override is not None:
        free &= free_override
    kw = {}
    if motion:
        rng = np.random.default_rng(3)
        kw = dict(motion=rng.normal(0, 2, (T, 4, 2)), motion_weight=rng.random((T, 4)))
    return SegmentProblem(Q, M, model.bone_ends, model.discs, truth, free, tem, HH, RR, st, 0.5,
                          0.25, 0.0015, 0.5, **kw)


def test_objective_gradient_matches_finite_differences(arm):
    frames, truth = arm[0][:6], arm[1][:6].copy()
    keep = np.ones(truth.shape[:2], bool)
    keep[3, 1] = False                                    # one fixed (user-placed) entry
    prob = _problem(frames, truth, keep, motion=True)
    rng = np.random.default_rng(0)
    z = prob.initial_guess(truth) + np.r_[rng.normal(0, 2, prob.n_x), np.zeros(prob.n_beta)]
    z[prob.n_x:] = np.clip(z[prob.n_x:] + rng.normal(0, 0.1, prob.n_beta), 0.05, 0.95)
    grad = prob.jac(z).T @ prob.fun(z)

    def cost(z):
        return 0.5 * np.sum(prob.fun(z) ** 2)

    h = 1e-6
    fd = np.array([(cost(z + h * e) - cost(z - h * e)) / (2 * h) for e in np.eye(prob.n)])
    np.testing.assert_allclose(grad, fd, atol=1e-7 * max(1.0, np.abs(fd).max()))
    assert prob.jac(z).shape == (prob.m, prob.n)


def test_compressed_residuals_give_the_lorentzian_cost(arm):
    frames, truth = arm[0][:5], arm[1][:5]
    prob = _problem(frames, truth)
    z = prob.initial_guess()
    X, beta = prob.unpack(z)
    p, _ = prob.histograms(X, jacobian=False)
    b = beta[1:-1, :, None]
    H = (1 - b) * prob.h0 + b * prob.h1
    # rho = log(1 + d^2 / (2 sigma^2)) with d^2 = |sqrt(p) - sqrt(H)|^2 / 2 (regularised)
    d2 = 0.5 * np.sum((np.sqrt(p + 1e-3) - np.sqrt(H + 1e-3)) ** 2, axis=2)
    expected = np.sum(np.log1p(d2 / (2 * 0.25 ** 2)))
    six_rows_per_region = prob.fun(z)[:prob.n_hist_rows]
    assert prob.n_hist_rows == 6 * prob.n_in * prob.R
    assert 0.5 * np.sum(six_rows_per_region ** 2) == pytest.approx(expected, rel=1e-9)
    # the regularised distance stays close to the Bhattacharyya distance
    np.testing.assert_allclose(np.sqrt(d2), prob.distances(z)[1:-1], atol=0.05)
    assert prob.bounds()[0][prob.n_x:].min() == 0 and prob.bounds()[1][prob.n_x:].max() == 1


# ----------------------------------------------------------------- model
def test_model_tracks_bones_whose_ends_are_both_tracked_and_discs_for_points():
    m = build_model(["knee.L", "ankle.L", "hip.L", "wrist.R", "knee.L"])
    assert m.points == ("knee.L", "ankle.L", "hip.L", "wrist.R")
    assert m.bones == ("femur.L", "tibia.L")
    assert [m.points[i] for i in m.bone_ends[0]] == ["hip.L", "knee.L"]
    assert len(m.discs) == 4
    bare = build_model(["knee.L", "ankle.L", "wrist.R"], joint_discs=False)
    assert [bare.points[i] for i in bare.discs] == ["wrist.R"]
    with pytest.raises(ValueError, match="kneee"):
        build_model(["kneee.L"])


# ----------------------------------------------------------------- segment
def _linear(truth):
    w = np.linspace(0, 1, len(truth))[:, None, None]
    return (1 - w) * truth[0] + w * truth[-1]


def test_tracks_a_swinging_arm_far_better_than_interpolation(arm):
    frames, truth = arm
    model, res = _track(frames, truth)
    err = np.linalg.norm(res.uv - truth, axis=2)[1:-1]
    lin = np.linalg.norm(_linear(truth) - truth, axis=2)[1:-1]
    assert lin[:, 1:3].mean() > 10              # elbow and wrist are far from linear
    assert err.mean() < 2.0 and err.max() < 8.0, err.round(1)
    assert err.mean() < lin.mean() / 5
    conf, lost = point_confidence(model, res)
    assert lost.mean() < 0.1                    # a clean, textured arm is hardly ever lost
    assert np.median(conf[1:-1]) > 0.8


@pytest.mark.parametrize("init", ["linear", "flow"])
def test_other_starts_also_track_the_arm(arm, init):
    frames, truth = arm                       # "linear" is the paper's start
    _, res = _track(frames, truth, options=TrackOptions(init=init))
    err = np.linalg.norm(res.uv - truth, axis=2)[1:-1]
    assert err.mean() < 3.0
    with pytest.raises(ValueError, match="init"):
        _track(frames, truth, options=TrackOptions(init="guess"))


def test_user_constraint_is_kept_exactly_and_pulls_the_track(arm):
    frames, truth = arm
    offset = np.array([6.0, -5.0])               # a deliberate offset the image disagrees with
    wrong = truth[8, 2] + offset
    _, free = _track(frames, truth)
    model, res = _track(frames, truth, constraints={(8, 2): tuple(wrong)})
    np.testing.assert_array_equal(res.uv[8, 2], wrong)
    assert not np.allclose(free.uv[8, 2], wrong)
    # the neighbours lean towards the constraint; far frames hardly move
    assert np.dot(res.uv[7, 2] - free.uv[7, 2], offset) > 0
    assert np.dot(res.uv[9, 2] - free.uv[9, 2], offset) > 0
    assert np.linalg.norm(res.uv[2] - free.uv[2], axis=1).max() < 2.0
    with pytest.raises(ValueError, match="between the keyframes"):
        _track(frames, truth, constraints={(0, 1): (1.0, 2.0)})


def test_occluded_points_are_reported_lost_not_wrong():
    hidden = range(6, 11)
    frames, truth = arm_video(occluder=(hidden, (0, 0), 0))
    # put the bar where the elbow is during the hidden frames
    elbow_x = truth[list(hidden), 1, 0].mean()
    frames, truth = arm_video(occluder=(hidden, (elbow_x, 0), 16))
    model, res = _track(frames, truth)
    conf, lost = point_confidence(model, res)
    err = np.linalg.norm(res.uv - truth, axis=2)
    reported = ~lost
    assert err[reported].max() <= 15.0, err.round(1)
    covered = np.abs(truth[:, :, 0] - elbow_x) < 16
    covered[[t for t in range(len(frames)) if t not in hidden]] = False
    assert lost[covered].mean() >= 0.5          # most covered points are left unobserved
    assert lost[~covered].mean() < 0.2          # and few visible ones


def test_segment_needs_a_frame_between_keyframes(arm):
    model = build_model(ARM)
    Q = quantize(arm[0][:2])
    with pytest.raises(ValueError, match="at least one frame"):
        track_segment(Q, model, arm[1][0], arm[1][1])


# ----------------------------------------------------------------- stage on a generated scene
LEGS = ["hip.L", "knee.L", "ankle.L", "hip.R", "knee.R", "ankle.R"]


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    from solvers.scenes import make_scene, procedural_jump

    motion = procedural_jump(fps=30.0).subclip(1, 31)
    out = tmp_path_factory.mktemp("scene")
    sc = make_scene(motion, "static_known", noise_px=0.0, keyframes=[1, 16, 31], out_dir=out,
                    track_points=LEGS, seed=2)
    return sc


def _errors(capture, truth, source="track"):
    o = capture.actors[0].observations
    m = o.source == source
    return np.array([np.linalg.norm(uv - truth.uv[truth.index(f)][p])
                     for f, p, uv in zip(o.frame[m], o.point[m], o.uv[m])])


def test_track_capture_adds_accurate_track_observations(scene):
    capture = load_capture(scene.capture_path)
    log = Log()
    out = track_capture(capture, log)
    a0, a1 = capture.actors[0], out.actors[0]
    user = a1.observations.select(a1.observations.source != "track")
    assert user == a0.observations.select(a0.observations.source != "track")
    o = a1.observations
    track = o.source == "track"
    assert set(o.frame[track]) <= set(range(2, 31)) - {16}
    assert set(o.point[track]) <= {POINT_INDEX[p] for p in LEGS}
    assert track.sum() >= 0.8 * 27 * len(LEGS)
    assert np.all((o.weight[track] > 0) & (o.weight[track] <= 1))
    err = _errors(out, scene.ground_truth)
    assert err.mean() < 3.0 and err.max() < 15.0
    assert capture.actors[0] is a0 and len(a0.observations) < len(o)     # input untouched
    assert any("tracked" in text for _, text in log.messages)


def test_a_drag_makes_only_its_segment_stale_and_is_kept(scene):
    capture = load_capture(scene.capture_path)
    tracked = track_capture(capture, Log())
    actor = tracked.actors[0]
    assert stale_segments(actor) == []
    knee = POINT_INDEX["knee.L"]
    truth_uv = scene.ground_truth.uv[scene.ground_truth.index(22)][knee]
    drag = Observations([22], [knee], [truth_uv + (3.0, 0.0)], ["drag"])
    actor.observations = Observations.concat(actor.observations, drag)
    assert stale_segments(actor) == [(16, 31)]
    assert segments_to_track(actor, [5]) == [(1, 16)]
    assert segments_to_track(actor, [16]) == [(1, 16), (16, 31)]
    again = track_capture(tracked, Log(), segments="stale")
    o0, o1 = actor.observations, again.actors[0].observations
    first0 = o0.select((o0.source == "track") & (o0.frame < 16))
    first1 = o1.select((o1.source == "track") & (o1.frame < 16))
    assert first0 == first1                                  # the other segment is untouched
    at = o1.select((o1.frame == 22) & (o1.point == knee))
    assert list(at.source) == ["drag"]                       # no track row where the user dragged
    near = o1.select((o1.frame == 21) & (o1.point == knee) & (o1.source == "track"))
    assert len(near) == 0 or np.linalg.norm(near.uv[0] - (truth_uv + (3.0, 0.0))) < 12
    assert stale_segments(again.actors[0]) == []


def _doc(scene):
    return json.loads(Path(scene.capture_path).read_text())


def test_a_phone_s_portrait_clip_tracks_as_the_upright_one(scene, tmp_path):
    """The scene's clip as a phone stores a portrait one (on its side, a quarter-turn display
    rotation in its track matrix): annotated as Blender 4.4 on shows it (upright), the
    tracker reads it turned and tracks as well as from the same clip stored upright."""
    import importlib.util
    spec = importlib.util.spec_from_file_location(
        "_vm_test_load", Path(__file__).resolve().parents[1] / "helpers" / "load.py")
    load = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(load)
    lm = load.helper("lens_movie")
    doc = _doc(scene)
    v = doc["video"]
    frames = [img for _, img in read_frames(str(Path(scene.capture_path).parent / v["path"]), v["frame_start"],
                                           v["frame_end"], v["width"], v["height"])]
    upright = tmp_path / "upright.mp4"
    lm.write_movie(upright, frames)
    phone = tmp_path / "IMG_0003.MOV"
    phone.write_bytes(lm.with_display_rotation(lm.write_movie(tmp_path / "stored.mp4",
                                                              lm.stored_turned(frames, 90)), 90))
    errors = {}
    for label, path in (("upright", upright), ("phone", phone)):
        doc["video"]["path"] = str(path)
        out = track_capture(_parse(doc, scene), Log())
        errors[label] = _errors(out, scene.ground_truth)
    assert len(errors["phone"]) >= 0.8 * 27 * len(LEGS)
    assert errors["phone"].mean() < 3.0
    assert abs(errors["phone"].mean() - errors["upright"].mean()) < 0.3


def _parse(doc, scene):
    return parse_capture(doc, str(Path(scene.capture_path).parent))


def test_bad_video_is_a_document_error_naming_the_video(scene):
    doc = _doc(scene)
    doc["video"]["path"] = "missing.mp4"
    with pytest.raises(DocumentError, match="missing.mp4") as e:
        track_capture(_parse(doc, scene), Log())
    assert e.value.path == "video.path"
    wide = _doc(scene)
    wide["video"]["width"] = 800                      # the file is 640 wide
    wide["camera"]["principal_px"] = [400.0, 180.0]
    long = _doc(scene)                                # the file has 31 frames
    long["video"]["frame_end"] = 40
    long["actors"][0]["keyframes"] = [1, 16, 40]
    for o in long["actors"][0]["observations"]:
        if o["frame"] == 31:
            o["frame"] = 40
    for d, pattern in ((wide, "640x360.*800x360"), (long, "40")):
        with pytest.raises(DocumentError, match=pattern) as e:
            track_capture(_parse(d, scene), Log())
        assert e.value.path == "video.path"


def test_unannotated_track_point_and_close_keyframes_are_named(scene):
    doc = _doc(scene)
    obs = doc["actors"][0]["observations"]
    doc["actors"][0]["observations"] = [o for o in obs if not (o["frame"] == 16 and o["point"] == "knee.R")]
    with pytest.raises(DocumentError, match="knee.R.*keyframe 16") as e:
        track_capture(_parse(doc, scene), Log())
    assert e.value.path == "actors[0].track_points"
    doc = _doc(scene)
    doc["actors"][0]["keyframes"] = [1, 16, 17, 31]
    for p in LEGS:
        uv = scene.ground_truth.uv[scene.ground_truth.index(17)][POINT_INDEX[p]]
        doc["actors"][0]["observations"].append({"point": p, "frame": 17, "uv": list(map(float, uv)),
                                                 "source": "key"})
    with pytest.raises(DocumentError, match="keyframes 16 and 17") as e:
        track_capture(_parse(doc, scene), Log())
    assert e.value.path == "actors[0].keyframes"


def test_progress_is_reported_and_cancel_stops_between_segments(scene):
    from solvers.log import Cancelled

    capture = load_capture(scene.capture_path)
    seen = []
    track_capture(capture, Log(progress=lambda f, text: seen.append((f, text))))
    fractions = [f for f, _ in seen]
    assert fractions == sorted(fractions) and fractions[-1] == 1.0
    assert any("frames 16-31" in text for _, text in seen)
    with pytest.raises(Cancelled):
        track_capture(capture, Log(cancel=lambda: True))


def test_no_track_points_is_a_warning_not_an_error(scene):
    doc = _doc(scene)
    doc["actors"][0]["track_points"] = []
    log = Log()
    out = track_capture(_parse(doc, scene), log)
    assert log.count("WARNING") == 1
    assert out.actors[0].observations == _parse(doc, scene).actors[0].observations


def test_command_line_track(scene, tmp_path):
    out = tmp_path / "tracked.json"
    r = subprocess.run([sys.executable, "-m", "solvers", "track", scene.capture_path, "-o", str(out)],
                       cwd=REPO, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    tracked = load_capture(str(out))
    assert (tracked.actors[0].observations.source == "track").sum() > 100
    doc = _doc(scene)
    doc["video"]["path"] = "nowhere.mp4"
    bad = Path(scene.capture_path).parent / "bad.json"
    bad.write_text(json.dumps(doc))
    r = subprocess.run([sys.executable, "-m", "solvers", "track", str(bad), "-o", str(tmp_path / "x.json")],
                       cwd=REPO, capture_output=True, text=True, timeout=600)
    assert r.returncode == 2
    assert "video.path" in r.stderr and "nowhere.mp4" in r.stderr
    assert not (tmp_path / "x.json").exists()


def test_command_line_retracks_only_the_segments_overlapping_a_frame_range(scene, tmp_path):
    tracked = tmp_path / "tracked.json"
    r = subprocess.run([sys.executable, "-m", "solvers", "track", scene.capture_path, "-o", str(tracked)],
                       cwd=REPO, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    # the user drags the knee at frame 22 (segment 16..31) and re-tracks frames 20..25
    knee = POINT_INDEX["knee.L"]
    truth_uv = scene.ground_truth.uv[scene.ground_truth.index(22)][knee]
    capture = load_capture(str(tracked))
    actor = capture.actors[0]
    drag = Observations([22], [knee], [truth_uv + (3.0, 0.0)], ["drag"])
    dragged = tmp_path / "dragged.json"
    actor = dataclasses.replace(actor, observations=Observations.concat(actor.observations, drag))
    save_capture(str(dragged), dataclasses.replace(capture, actors=[actor]))
    out = tmp_path / "again.json"
    r = subprocess.run([sys.executable, "-m", "solvers", "track", str(dragged), "-o", str(out),
                        "--segments", "20..25"], cwd=REPO, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    o0, o1 = actor.observations, load_capture(str(out)).actors[0].observations
    first0 = o0.select((o0.source == "track") & (o0.frame < 16))
    first1 = o1.select((o1.source == "track") & (o1.frame < 16))
    assert len(first0) > 0 and first0 == first1               # the other segment is the input's
    at = o1.select((o1.frame == 22) & (o1.point == knee))
    assert list(at.source) == ["drag"]                        # re-tracked through the drag
    assert stale_segments(load_capture(str(out)).actors[0]) == []
    # bad ranges: exit 2, one line naming --segments, nothing written
    for bad in ("40..50", "25..20", "abc"):
        x = tmp_path / "x.json"
        r = subprocess.run([sys.executable, "-m", "solvers", "track", str(dragged), "-o", str(x),
                            "--segments", bad], cwd=REPO, capture_output=True, text=True, timeout=600)
        assert r.returncode == 2, (bad, r.stderr)
        assert "--segments" in r.stderr and len(r.stderr.strip().splitlines()) == 1
        assert not x.exists()
    assert segments_to_track(actor, range(17, 21)) == [(16, 31)]
    assert segments_to_track(actor, range(10, 21)) == [(1, 16), (16, 31)]
    assert segments_to_track(actor, range(32, 40)) == []


def test_reading_past_the_end_of_the_video_names_the_frame(tmp_path):
    from solvers.tracking.video import read_frames

    path = tmp_path / "short.avi"
    w = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 30, (64, 48))
    for i in range(5):
        w.write(np.full((48, 64, 3), 40 * i, np.uint8))
    w.release()
    frames = list(read_frames(str(path), 2, 4, 64, 48))
    assert [f for f, _ in frames] == [2, 3, 4]
    assert frames[0][1].mean() == pytest.approx(40, abs=3)   # clip frame 2 is the file's second
    with pytest.raises(DocumentError, match="frame 6") as e:
        list(read_frames(str(path), 1, 8, 64, 48))
    assert e.value.path == "video.path"
    with pytest.raises(DocumentError, match="32x48"):
        list(read_frames(str(path), 1, 2, 32, 48))
