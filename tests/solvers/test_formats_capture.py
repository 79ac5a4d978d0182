"""Capture documents: parsing, validation messages, round trip, saving, video checks."""

import json
import math
import os

import numpy as np
import pytest

from solvers.formats import (DocumentError, Camera, Capture, Observations, capture_to_dict, load_capture,
                             parse_capture, save_capture, validate_capture, validate_video)
from solvers.formats.examples import example_capture_doc
from solvers.log import Log
from solvers.names import POINTS

NAN, INF = float("nan"), float("inf")
R_FLIP = [[1, 0, 0], [0, 0, -1], [0, 1, 0]]


def actor(d):
    return d["actors"][0]


def error_of(doc):
    with pytest.raises(DocumentError) as info:
        parse_capture(doc)
    return info.value


def moving_camera(frames, skip=()):
    return {str(f): {"R": R_FLIP, "t": [0, 1.2, 4.5 + 0.01 * f]} for f in frames if f not in skip}


# ---------------------------------------------------------------- valid documents

def test_example_parses_into_typed_fields():
    c = parse_capture(example_capture_doc())
    assert (c.video.width, c.video.height, c.video.fps) == (1280, 720, 30.0)
    assert list(c.video.frames) == list(range(1, 121))
    a = c.actors[0]
    assert a.name == "athlete" and a.mass_kg == 70.0 and a.height_m is None
    assert a.keyframes == [1, 24, 60, 120]
    assert a.observations.frame.dtype == np.int64 and a.observations.uv.shape == (4, 2)
    assert a.bone_directions == {1: {"femur.L": "parent_closer", "tibia.R": "parallel"}}
    kinds = [(k.kind, k.points, k.start, k.end) for k in a.contacts]
    assert kinds[2] == ("distance", ("wrist.L", "wrist.R"), 1, 120)
    assert a.contacts[0].point == "toe.L"
    assert a.track_points == ["ankle.L", "knee.L", "hip.L"]


def test_observation_helpers():
    a = parse_capture(example_capture_doc()).actors[0]
    point, uv, source, weight = a.observations_at(2)
    assert [POINTS[i] for i in point] == ["knee.L", "knee.L"]
    assert sorted(source) == ["drag", "track"]
    assert weight[list(source).index("drag")] == 4.0
    key = a.keyframe_uv(1)
    assert key.shape == (18, 2)
    assert np.allclose(key[POINTS.index("knee.L")], [612.4, 455.0])
    assert np.isnan(key[POINTS.index("pelvis")]).all()
    assert np.count_nonzero(~np.isnan(key[:, 0])) == 2
    # a drag correction outranks the tracker at the same frame
    assert np.allclose(a.uv_at(2)[POINTS.index("knee.L")], [613.5, 456.0])
    assert np.allclose(a.uv_at(2, sources=("track",))[POINTS.index("knee.L")], [613.0, 455.5])
    with pytest.raises(ValueError, match="not a keyframe"):
        a.keyframe_uv(2)
    assert [c.kind for c in a.contacts_at(25)] == ["distance"]
    assert a.bone_directions_at(24) == {}


def test_camera_helpers_static_unknown_and_moving():
    d = example_capture_doc()
    c = parse_capture(d).camera
    assert not c.is_static_unknown and not c.is_moving
    R, t = c.pose(77)
    assert np.array_equal(R, np.array(R_FLIP, float)) and np.allclose(t, [0, 1.2, 4.5])
    assert c.focal(5) == 1450.0

    d["camera"] = {"focal_px": None}
    c = parse_capture(d).camera
    assert c.is_static_unknown and c.pose(3) is None and c.focal(3) is None
    assert np.array_equal(c.principal_px, [640.0, 360.0])  # defaults to the image centre

    d["camera"] = {"focal_px": 1000.0, "extrinsics": moving_camera(range(1, 121)),
                   "focal_px_per_frame": {str(f): 1000.0 + f for f in range(1, 121)}}
    c = parse_capture(d).camera
    assert c.is_moving and not c.is_static_unknown
    assert np.allclose(c.pose(10)[1], [0, 1.2, 4.6])
    assert c.focal(10) == 1010.0
    with pytest.raises(KeyError):
        c.pose(500)


def test_round_trip_is_exact_and_plain_json():
    d = example_capture_doc()
    d["camera"]["extrinsics"] = moving_camera(range(1, 121))
    d["actors"][0]["height_m"] = 1.82
    first = parse_capture(d)
    out = capture_to_dict(first)
    text = json.dumps(out, allow_nan=False)  # strict JSON, no numpy types
    again = parse_capture(json.loads(text))
    assert again == first
    assert capture_to_dict(again) == out
    assert out["actors"][0]["observations"][0].keys() >= {"point", "frame", "uv", "source"}
    assert set(out) == {"format", "video", "camera", "actors"}
    assert set(out["actors"][0]) == {"name", "mass_kg", "height_m", "keyframes", "observations",
                                     "bone_directions", "contacts", "track_points"}
    changed = parse_capture(d)
    changed.actors[0].observations.uv[0, 0] += 1e-9
    assert changed != first


def test_annotation_precision_is_optional_and_round_trips():
    d = example_capture_doc()
    assert parse_capture(d).actors[0].annotation_sigma_px is None
    assert "annotation_sigma_px" not in capture_to_dict(parse_capture(d))["actors"][0]
    actor(d)["annotation_sigma_px"] = 0.0
    a = parse_capture(d).actors[0]
    assert a.annotation_sigma_px == 0.0
    assert capture_to_dict(parse_capture(d))["actors"][0]["annotation_sigma_px"] == 0.0


def test_pose_prior_is_optional_and_round_trips():
    d = example_capture_doc()
    assert parse_capture(d).actors[0].pose_prior is None
    assert "pose_prior" not in capture_to_dict(parse_capture(d))["actors"][0]
    actor(d)["pose_prior"] = "minimal"
    assert parse_capture(d).actors[0].pose_prior == "minimal"
    assert capture_to_dict(parse_capture(d))["actors"][0]["pose_prior"] == "minimal"


def test_sole_heights_are_optional_and_round_trip():
    d = example_capture_doc()
    assert parse_capture(d).actors[0].sole_heights_m is None
    assert "sole_heights_m" not in capture_to_dict(parse_capture(d))["actors"][0]
    actor(d)["sole_heights_m"] = {"ankle": 0.13}
    assert parse_capture(d).actors[0].sole_heights_m == {"ankle": 0.13}
    actor(d)["sole_heights_m"] = {"ankle": 0.13, "toe": 0.02}
    assert capture_to_dict(parse_capture(d))["actors"][0]["sole_heights_m"] == {"ankle": 0.13, "toe": 0.02}


@pytest.mark.parametrize("value,path,fragment", [
    ({"heel": 0.1}, "actors[0].sole_heights_m", "unknown key \"heel\""),
    ({"ankle": 0.0}, "actors[0].sole_heights_m.ankle", "above 0"),
    ({"toe": 12.0}, "actors[0].sole_heights_m.toe", "at most 0.4"),
    ({"ankle": "7 cm"}, "actors[0].sole_heights_m.ankle", "number"),
    ([0.07, 0.02], "actors[0].sole_heights_m", "object"),
])
def test_bad_sole_heights_name_the_field(value, path, fragment):
    d = example_capture_doc()
    actor(d)["sole_heights_m"] = value
    e = error_of(d)
    assert e.path == path and fragment in str(e)


def test_footwear_lift_is_optional_and_round_trips():
    d = example_capture_doc()
    assert parse_capture(d).actors[0].footwear_lift_m is None
    assert "footwear_lift_m" not in capture_to_dict(parse_capture(d))["actors"][0]
    actor(d)["footwear_lift_m"] = {"ankle": 0.03, "toe": 0.0}
    assert parse_capture(d).actors[0].footwear_lift_m == {"ankle": 0.03, "toe": 0.0}
    assert capture_to_dict(parse_capture(d))["actors"][0]["footwear_lift_m"] == {"ankle": 0.03, "toe": 0.0}
    actor(d)["footwear_lift_m"] = {"ankle": 0.03}
    actor(d)["sole_heights_m"] = {"toe": 0.05}      # a measured ball beside a lifted heel
    a = parse_capture(d).actors[0]
    assert (a.sole_heights_m, a.footwear_lift_m) == ({"toe": 0.05}, {"ankle": 0.03})


@pytest.mark.parametrize("value,path,fragment", [
    ({"heel": 0.03}, "actors[0].footwear_lift_m", "unknown key \"heel\""),
    ({"ankle": -0.01}, "actors[0].footwear_lift_m.ankle", "from 0 to 0.2"),
    ({"toe": 3.0}, "actors[0].footwear_lift_m.toe", "give sole_heights_m"),
    ({"ankle": "3 cm"}, "actors[0].footwear_lift_m.ankle", "number"),
    ([0.03, 0.03], "actors[0].footwear_lift_m", "object"),
])
def test_bad_footwear_lift_names_the_field(value, path, fragment):
    d = example_capture_doc()
    actor(d)["footwear_lift_m"] = value
    e = error_of(d)
    assert e.path == path and fragment in str(e)


def test_a_sole_given_both_as_a_height_and_as_a_lift_is_refused():
    d = example_capture_doc()
    actor(d)["sole_heights_m"] = {"ankle": 0.11}
    actor(d)["footwear_lift_m"] = {"ankle": 0.03, "toe": 0.03}
    e = error_of(d)
    assert e.path == "actors[0].footwear_lift_m" and "\"ankle\" is given in sole_heights_m too" in str(e)


def test_world_up_is_optional_and_round_trips():
    d = example_capture_doc()
    d["camera"]["extrinsics"] = None
    assert parse_capture(d).camera.world_up is None
    assert "world_up" not in capture_to_dict(parse_capture(d))["camera"]
    d["camera"]["world_up"] = {"direction": [0.0, -2.0, -0.2], "sigma_deg": 0.3}
    up, sigma = parse_capture(d).camera.world_up
    assert np.linalg.norm(up) == pytest.approx(1.0) and up[1] < 0 and sigma == 0.3
    out = capture_to_dict(parse_capture(d))["camera"]["world_up"]
    assert out["sigma_deg"] == 0.3 and out["direction"] == pytest.approx(list(up))


@pytest.mark.parametrize("value,pose,path,fragment", [
    ({"direction": [0, -1, 0], "sigma_deg": 0.3}, True, "camera.world_up", "unknown pose"),
    ({"direction": [0, 0, 0], "sigma_deg": 0.3}, False, "camera.world_up.direction", "zero vector"),
    ({"direction": [0, -1], "sigma_deg": 0.3}, False, "camera.world_up.direction", "3"),
    ({"direction": [0, -1, 0]}, False, "camera.world_up.sigma_deg", "missing required field"),
    ({"direction": [0, -1, 0], "sigma_deg": 60.0}, False, "camera.world_up.sigma_deg", "at most 45"),
    ({"direction": [0, -1, 0], "sigma_deg": 0.0}, False, "camera.world_up.sigma_deg", "positive"),
    ([0, -1, 0], False, "camera.world_up", "object"),
])
def test_bad_world_up_names_the_field(value, pose, path, fragment):
    d = example_capture_doc()
    if not pose:
        d["camera"]["extrinsics"] = None
    d["camera"]["world_up"] = value
    e = error_of(d)
    assert e.path == path and fragment in str(e), (e.path, str(e))


def test_unknown_fields_are_kept_for_forward_compatibility():
    d = example_capture_doc()
    d["made_by"] = "videomocap 1.2"
    d["video"]["codec"] = "h264"
    d["camera"]["sensor_mm"] = 36.0
    actor(d)["colour"] = [1, 0, 0]
    out = capture_to_dict(parse_capture(d))
    assert out["made_by"] == "videomocap 1.2" and out["video"]["codec"] == "h264"
    assert out["camera"]["sensor_mm"] == 36.0 and out["actors"][0]["colour"] == [1, 0, 0]


def test_optional_actor_fields_default_to_empty():
    d = example_capture_doc()
    for k in ("observations", "bone_directions", "contacts", "track_points"):
        del actor(d)[k]
    a = parse_capture(d).actors[0]
    assert len(a.observations) == 0 and a.bone_directions == {} and a.contacts == [] and a.track_points == []


def test_observations_concat_and_select_keep_order():
    a = parse_capture(example_capture_doc()).actors[0]
    extra = Observations([1], [POINTS.index("pelvis")], [[10.0, 20.0]], ["track"])
    both = Observations.concat(a.observations, extra)
    assert len(both) == 5 and list(both.frame) == sorted(both.frame)
    assert both.weight[both.point == 0][0] == 1.0
    assert len(both.select(both.source == "track")) == 2


# ---------------------------------------------------------------- every rule names its path

def _set(path_fn, value):
    def mutate(d):
        path_fn(d, value)
    return mutate


CASES = [
    # format
    ("format-unknown", lambda d: d.update(format="videomocap.capture/2"), "format",
     "unknown format \"videomocap.capture/2\"; this reader knows \"videomocap.capture/1\""),
    ("format-result", lambda d: d.update(format="videomocap.result/1"), "format", "this is a result document"),
    ("format-missing", lambda d: d.pop("format"), "format", "missing required field"),
    # video
    ("video-missing", lambda d: d.pop("video"), "video", "missing required field"),
    ("width-missing", lambda d: d["video"].pop("width"), "video.width", "missing required field"),
    ("width-string", lambda d: d["video"].update(width="1280"), "video.width",
     'expected a positive integer, got "1280"'),
    ("width-zero", lambda d: d["video"].update(width=0), "video.width", "positive integer"),
    ("height-fraction", lambda d: d["video"].update(height=720.5), "video.height", "positive integer"),
    ("fps-zero", lambda d: d["video"].update(fps=0), "video.fps", "positive number"),
    ("fps-nan", lambda d: d["video"].update(fps=NAN), "video.fps", "got NaN"),
    ("fps-bool", lambda d: d["video"].update(fps=True), "video.fps", "got true"),
    ("frame-range-reversed", lambda d: d["video"].update(frame_end=0), "video.frame_end",
     "before frame_start"),
    ("path-empty", lambda d: d["video"].update(path=""), "video.path", "file path or null"),
    # camera
    ("focal-negative", lambda d: d["camera"].update(focal_px=-5), "camera.focal_px", "positive number"),
    ("focal-inf", lambda d: d["camera"].update(focal_px=INF), "camera.focal_px", "got Infinity"),
    ("principal-short", lambda d: d["camera"].update(principal_px=[640]), "camera.principal_px",
     "expected 2 finite numbers"),
    ("principal-nan", lambda d: d["camera"].update(principal_px=[NAN, 360]), "camera.principal_px", "NaN"),
    ("R-not-orthonormal", lambda d: d["camera"]["extrinsics"]["static"].update(R=[[1, 0, 0], [0, 1, 0], [0, 0, 1.001]]),
     'camera.extrinsics["static"].R', "not a rotation matrix"),
    ("R-reflection", lambda d: d["camera"]["extrinsics"]["static"].update(R=[[-1, 0, 0], [0, 1, 0], [0, 0, 1]]),
     'camera.extrinsics["static"].R', "determinant is -1"),
    ("R-shape", lambda d: d["camera"]["extrinsics"]["static"].update(R=[[1, 0], [0, 1]]),
     'camera.extrinsics["static"].R', "3x3"),
    ("sigma-negative", lambda d: d["actors"][0].update(annotation_sigma_px=-1.0),
     "actors[0].annotation_sigma_px", "non-negative number of pixels"),
    ("sigma-text", lambda d: d["actors"][0].update(annotation_sigma_px="2px"),
     "actors[0].annotation_sigma_px", "finite number"),
    ("pose-prior", lambda d: d["actors"][0].update(pose_prior="yoga"),
     "actors[0].pose_prior", 'expected one of "learnt", "minimal", got "yoga"'),
    ("R-nan", lambda d: d["camera"]["extrinsics"]["static"].update(R=[[1, 0, 0], [0, NAN, -1], [0, 1, 0]]),
     'camera.extrinsics["static"].R[1]', "got [0, NaN, -1]"),
    ("t-inf", lambda d: d["camera"]["extrinsics"]["static"].update(t=[0, INF, 1]),
     'camera.extrinsics["static"].t', "expected 3 finite numbers"),
    ("t-missing", lambda d: d["camera"]["extrinsics"]["static"].pop("t"),
     'camera.extrinsics["static"].t', "missing required field"),
    ("static-and-frames", lambda d: d["camera"]["extrinsics"].update({"3": {"R": R_FLIP, "t": [0, 0, 1]}}),
     "camera.extrinsics", '"static" pose holds for every frame'),
    # the spec's own example: a single per-frame pose is not a moving camera
    ("moving-one-frame", lambda d: d["camera"].update(extrinsics={"12": {"R": R_FLIP, "t": [0, 1.2, 4.5]}}),
     "camera.extrinsics", "missing 1..11, 13..120"),
    ("moving-gap", lambda d: d["camera"].update(extrinsics=moving_camera(range(1, 121), skip=(50, 51))),
     "camera.extrinsics", "missing 50..51"),
    ("extrinsics-key-range", lambda d: d["camera"].update(extrinsics=moving_camera(range(0, 121))),
     'camera.extrinsics["0"]', "outside the video range 1..120"),
    ("extrinsics-key-text", lambda d: d["camera"].update(extrinsics={"first": {"R": R_FLIP, "t": [0, 0, 1]}}),
     'camera.extrinsics["first"]', "frame number"),
    ("zoom-gap", lambda d: d["camera"].update(focal_px_per_frame={"1": 1000.0}), "camera.focal_px_per_frame",
     "missing 2..120"),
    ("zoom-nan", lambda d: d["camera"].update(focal_px_per_frame={"1": NAN}),
     'camera.focal_px_per_frame["1"]', "positive number"),
    # actors
    ("actors-missing", lambda d: d.pop("actors"), "actors", "missing required field"),
    ("actors-empty", lambda d: d.update(actors=[]), "actors", "at least one actor"),
    ("actor-not-object", lambda d: d.update(actors=["athlete"]), "actors[0]", "expected an actor object"),
    ("name-missing", lambda d: actor(d).pop("name"), "actors[0].name", "missing required field"),
    ("name-duplicate", lambda d: d["actors"].append(json.loads(json.dumps(actor(d)))), "actors[1].name",
     "duplicate actor name \"athlete\" (also actors[0])"),
    ("mass-zero", lambda d: actor(d).update(mass_kg=0), "actors[0].mass_kg", "positive number, got 0"),
    ("mass-missing", lambda d: actor(d).pop("mass_kg"), "actors[0].mass_kg", "missing required field"),
    ("mass-nan", lambda d: actor(d).update(mass_kg=NAN), "actors[0].mass_kg", "NaN"),
    ("height-negative", lambda d: actor(d).update(height_m=-1.8), "actors[0].height_m", "positive number"),
    # keyframes
    ("keyframes-one", lambda d: actor(d).update(keyframes=[1]), "actors[0].keyframes", "at least two keyframes"),
    ("keyframes-duplicate", lambda d: actor(d).update(keyframes=[1, 24, 1]), "actors[0].keyframes[2]",
     "keyframe 1 is listed twice"),
    ("keyframes-range", lambda d: actor(d).update(keyframes=[1, 121]), "actors[0].keyframes[1]",
     "outside the video range 1..120"),
    ("keyframes-missing", lambda d: actor(d).pop("keyframes"), "actors[0].keyframes", "missing required field"),
    # observations
    ("uv-nan", lambda d: actor(d)["observations"][0].update(uv=[NAN, 3]), "actors[0].observations[0].uv",
     "expected 2 finite numbers, got [NaN, 3]"),
    ("uv-three", lambda d: actor(d)["observations"][1].update(uv=[1, 2, 3]), "actors[0].observations[1].uv",
     "expected 2 finite numbers"),
    ("uv-missing", lambda d: actor(d)["observations"][1].pop("uv"), "actors[0].observations[1].uv",
     "missing required field"),
    ("uv-right-of-image", lambda d: actor(d)["observations"][2].update(uv=[1280.5, 10]),
     "actors[0].observations[2].uv", "outside the 1280x720 image"),
    ("uv-above-image", lambda d: actor(d)["observations"][2].update(uv=[10, -0.1]),
     "actors[0].observations[2].uv", "v = (1 - y) * height"),
    ("point-unknown", lambda d: actor(d)["observations"][0].update(point="knee.l"),
     "actors[0].observations[0].point", 'unknown point "knee.l"; did you mean "knee.L"?'),
    ("point-nonsense", lambda d: actor(d)["observations"][0].update(point="zzzz"),
     "actors[0].observations[0].point", "known: pelvis, thorax"),
    ("obs-frame-range", lambda d: actor(d)["observations"][3].update(frame=500), "actors[0].observations[3].frame",
     "frame 500 is outside the video range 1..120"),
    ("obs-frame-fraction", lambda d: actor(d)["observations"][3].update(frame=1.5),
     "actors[0].observations[3].frame", "expected an integer, got 1.5"),
    ("source-unknown", lambda d: actor(d)["observations"][0].update(source="auto"),
     "actors[0].observations[0].source", "expected one of key, track, drag"),
    ("source-missing", lambda d: actor(d)["observations"][0].pop("source"), "actors[0].observations[0].source",
     "missing required field"),
    ("weight-zero", lambda d: actor(d)["observations"][0].update(weight=0), "actors[0].observations[0].weight",
     "positive number"),
    ("weight-nan", lambda d: actor(d)["observations"][0].update(weight=NAN), "actors[0].observations[0].weight",
     "NaN"),
    ("obs-duplicate", lambda d: actor(d)["observations"].append(dict(actor(d)["observations"][1])),
     "actors[0].observations[4]", "duplicate observation of knee.L at frame 2 from track (also "
                                  "actors[0].observations[1])"),
    # bone directions
    ("bone-unknown", lambda d: actor(d)["bone_directions"]["1"].update({"femur.l": "parallel"}),
     'actors[0].bone_directions["1"]["femur.l"]', 'did you mean "femur.L"?'),
    ("direction-unknown", lambda d: actor(d)["bone_directions"]["1"].update({"femur.L": "closer"}),
     'actors[0].bone_directions["1"]["femur.L"]', "expected one of parent_closer, child_closer, parallel"),
    ("direction-frame-range", lambda d: actor(d)["bone_directions"].update({"121": {"femur.L": "parallel"}}),
     'actors[0].bone_directions["121"]', "outside the video range"),
    # contacts
    ("contact-kind", lambda d: actor(d)["contacts"][0].update(kind="slide"), "actors[0].contacts[0].kind",
     "expected one of ground, fixed, distance"),
    ("ground-on-hand", lambda d: actor(d)["contacts"][0].update(point="wrist.L"), "actors[0].contacts[0].point",
     'use kind "fixed"'),
    ("contact-point-unknown", lambda d: actor(d)["contacts"][3].update(point="hand.R"),
     "actors[0].contacts[3].point", "unknown point"),
    ("contact-point-missing", lambda d: actor(d)["contacts"][3].pop("point"), "actors[0].contacts[3].point",
     "missing required field"),
    ("ground-with-points", lambda d: actor(d)["contacts"][0].update(points=["toe.L", "toe.R"]),
     "actors[0].contacts[0].points", 'names one "point"'),
    ("distance-one-point", lambda d: actor(d)["contacts"][2].update(points=["wrist.L"]),
     "actors[0].contacts[2].points", "exactly 2 points, got 1"),
    ("distance-same-points", lambda d: actor(d)["contacts"][2].update(points=["wrist.L", "wrist.L"]),
     "actors[0].contacts[2].points", "must differ"),
    ("distance-unknown-point", lambda d: actor(d)["contacts"][2].update(points=["wrist.L", "wristR"]),
     "actors[0].contacts[2].points[1]", 'did you mean "wrist.R"?'),
    ("distance-with-point", lambda d: actor(d)["contacts"][2].update(point="wrist.L"),
     "actors[0].contacts[2].point", 'names two "points"'),
    ("contact-reversed", lambda d: actor(d)["contacts"][1].update(start=20, end=10), "actors[0].contacts[1].end",
     "end 10 is before start 20"),
    ("contact-range", lambda d: actor(d)["contacts"][1].update(end=130), "actors[0].contacts[1].end",
     "outside the video range"),
    ("contact-start-missing", lambda d: actor(d)["contacts"][1].pop("start"), "actors[0].contacts[1].start",
     "missing required field"),
    # track points
    ("track-point-unknown", lambda d: actor(d)["track_points"].append("knees.L"), "actors[0].track_points[3]",
     'did you mean "knee.L"?'),
    ("track-point-duplicate", lambda d: actor(d)["track_points"].append("hip.L"), "actors[0].track_points[3]",
     "listed twice"),
]


@pytest.mark.parametrize("mutate, path, fragment", [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_each_rule_names_the_field(mutate, path, fragment):
    d = example_capture_doc()
    mutate(d)
    e = error_of(d)
    assert e.path == path, str(e)
    assert fragment in e.problem, str(e)
    assert str(e) == f"{path}: {e.problem}" and "\n" not in str(e)
    assert isinstance(e, ValueError)


def test_error_message_of_the_brief():
    d = example_capture_doc()
    actor(d)["observations"] = [
        {"point": "head", "frame": f, "uv": [10.0, 10.0], "source": "key"} for f in range(1, 18)
    ] + [{"point": "knee.L", "frame": 1, "uv": [NAN, 3], "source": "key"}]
    assert str(error_of(d)) == "actors[0].observations[17].uv: expected 2 finite numbers, got [NaN, 3]"


def test_top_level_must_be_an_object():
    e = error_of([example_capture_doc()])
    assert e.path == "(document)" and "JSON object" in e.problem


def test_image_border_is_inside():
    d = example_capture_doc()
    actor(d)["observations"][0]["uv"] = [1280, 720]
    actor(d)["observations"][1]["uv"] = [0, 0]
    parse_capture(d)


def test_validate_capture_checks_objects_built_in_code():
    c = parse_capture(example_capture_doc())
    assert validate_capture(c) is c
    bad = Observations([5], [0], [[-3.0, 4.0]], ["track"])
    c.actors[0].observations = Observations.concat(c.actors[0].observations, bad)
    with pytest.raises(DocumentError, match=r"^actors\[0\]\.observations\[\d\]\.uv: .*outside"):
        validate_capture(c)


# ---------------------------------------------------------------- files

def test_load_reports_json_problems(tmp_path):
    p = tmp_path / "c.json"
    p.write_text('{"format": "videomocap.capture/1", "format": "x"}')
    with pytest.raises(DocumentError, match="duplicate key \"format\""):
        load_capture(p)
    p.write_text('{"format": ')
    with pytest.raises(DocumentError, match=r"^\(document\): not valid JSON: .* line 1 column 12"):
        load_capture(p)
    p.write_bytes(b'\xff\xfe{}')
    with pytest.raises(DocumentError, match="not UTF-8"):
        load_capture(p)
    with pytest.raises(OSError):
        load_capture(tmp_path / "absent.json")


def test_load_reads_nan_literal_and_names_it(tmp_path):
    text = json.dumps(example_capture_doc()).replace('"mass_kg": 70.0', '"mass_kg": NaN')
    p = tmp_path / "c.json"
    p.write_text(text)
    with pytest.raises(DocumentError) as info:
        load_capture(p)
    assert str(info.value) == "actors[0].mass_kg: expected a positive number, got NaN"


def test_save_and_load_round_trip_and_rebase_video_path(tmp_path):
    (tmp_path / "shots").mkdir()
    (tmp_path / "out").mkdir()
    src = tmp_path / "shots" / "capture.json"
    src.write_text(json.dumps(example_capture_doc()))
    c = load_capture(src)
    assert c.base_dir == str(tmp_path / "shots")
    assert c.video_file() == str(tmp_path / "shots" / "clip.mp4")
    dst = tmp_path / "out" / "tracked.json"
    save_capture(dst, c)
    saved = json.loads(dst.read_text())
    assert saved["video"]["path"] == "../shots/clip.mp4"
    again = load_capture(dst)
    assert again.video_file() == c.video_file()
    again.base_dir, again.video.path = c.base_dir, c.video.path
    assert again == c
    assert os.listdir(tmp_path / "out") == ["tracked.json"]


def test_save_rejects_invalid_capture_and_keeps_old_file(tmp_path):
    dst = tmp_path / "c.json"
    dst.write_text("old")
    c = parse_capture(example_capture_doc())
    c.actors[0].mass_kg = -1.0
    with pytest.raises(DocumentError, match=r"actors\[0\]\.mass_kg"):
        save_capture(dst, c)
    assert dst.read_text() == "old" and os.listdir(tmp_path) == ["c.json"]


def test_saved_file_is_small_strict_json(tmp_path):
    d = example_capture_doc()
    actor(d)["observations"] = [{"point": p, "frame": f, "uv": [1.5 * f, 2.0], "source": "track"}
                                for f in range(1, 121) for p in POINTS]
    c = parse_capture(d)
    dst = tmp_path / "c.json"
    save_capture(dst, c)
    text = dst.read_text()
    json.loads(text, parse_constant=lambda s: pytest.fail(f"non-standard JSON constant {s}"))
    assert text.count("\n") < 2200  # one line per observation, not one per number
    assert load_capture(dst).actors[0].observations == c.actors[0].observations


# ---------------------------------------------------------------- video

def _write_video(path, frames=12, size=(64, 48)):
    cv2 = pytest.importorskip("cv2")
    w = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 30, size)
    assert w.isOpened()
    for i in range(frames):
        w.write(np.full((size[1], size[0], 3), 20 * i, np.uint8))
    w.release()


def _video_capture(tmp_path, **video):
    d = example_capture_doc()
    d["video"].update(path="v.avi", width=64, height=48, frame_start=1, frame_end=12)
    d["video"].update(video)
    d["camera"]["principal_px"] = [32, 24]
    d["actors"][0].update(keyframes=[1, 12], observations=[], bone_directions={}, contacts=[])
    p = tmp_path / "capture.json"
    p.write_text(json.dumps(d))
    return load_capture(p)


def test_validate_video_accepts_matching_file(tmp_path):
    _write_video(tmp_path / "v.avi")
    log = Log()
    assert validate_video(_video_capture(tmp_path), log) == 12
    assert log.messages == []
    validate_video(_video_capture(tmp_path, fps=25.0), log)
    assert log.count("WARNING") == 1 and "30 fps" in log.messages[0][1]


@pytest.mark.parametrize("video, fragment", [
    ({"width": 640, "height": 48}, "the video is 64x48 but the capture says 640x48"),
    ({"frame_end": 13}, "the video has frames 1..12 but the capture spans 1..13"),
    ({"frame_start": 0}, "spans 0..12"),
    ({"path": "missing.avi"}, "cannot open the video"),
    ({"path": None}, "the tracker needs the video file"),
])
def test_validate_video_names_video_path(tmp_path, video, fragment):
    _write_video(tmp_path / "v.avi")
    with pytest.raises(DocumentError) as info:
        validate_video(_video_capture(tmp_path, **video))
    assert info.value.path == "video.path" and fragment in info.value.problem, str(info.value)


def test_validate_video_rejects_a_file_that_is_no_video(tmp_path):
    (tmp_path / "v.avi").write_text("not a video")
    with pytest.raises(DocumentError, match="^video.path: cannot open"):
        validate_video(_video_capture(tmp_path))


def test_camera_equality_and_intrinsics():
    c = Camera(1000.0, [1.0, 2.0])
    assert c == Camera(1000.0, np.array([1.0, 2.0]))
    assert np.array_equal(c.intrinsic_matrix(), [[1000, 0, 1], [0, 1000, 2], [0, 0, 1]])
    with pytest.raises(ValueError, match="unknown"):
        Camera(None, [1.0, 2.0]).intrinsic_matrix()
    assert math.isclose(Capture(None, c, []).camera.focal(3), 1000.0)
