"""Importing 2D keypoints of other tools (COCO-style keypoint JSON, OpenPose
JSON) as markers of the generated clip: the right markers at the right
frames, the name map and the derived points, and bad files refused with a
message and no change."""

import importlib.util
import json
from pathlib import Path

import bpy
import numpy as np
import pytest

from videomocap.solvers import names
from videomocap.videomocap_addon import keypoints as kp

_spec = importlib.util.spec_from_file_location(
    "_vm_test_load", Path(__file__).resolve().parents[1] / "helpers" / "load.py")
_load = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_load)
h = _load.helper("annotation_scene")

P = names.POINT_INDEX
FRAMES = (16, 30, 45)
# our point giving each COCO / OpenPose keypoint of the synthetic files
_COCO_FROM = {"left_shoulder": "shoulder.L", "right_shoulder": "shoulder.R",
              "left_elbow": "elbow.L", "right_elbow": "elbow.R", "left_wrist": "wrist.L",
              "right_wrist": "wrist.R", "left_hip": "hip.L", "right_hip": "hip.R",
              "left_knee": "knee.L", "right_knee": "knee.R", "left_ankle": "ankle.L",
              "right_ankle": "ankle.R"}
_BODY25_FROM = {"Neck": "thorax", "MidHip": "pelvis", "RShoulder": "shoulder.R",
                "RElbow": "elbow.R", "RWrist": "wrist.R", "LShoulder": "shoulder.L",
                "LElbow": "elbow.L", "LWrist": "wrist.L", "RHip": "hip.R", "RKnee": "knee.R",
                "RAnkle": "ankle.R", "LHip": "hip.L", "LKnee": "knee.L", "LAnkle": "ankle.L",
                "LBigToe": "toe.L", "RBigToe": "toe.R"}


@pytest.fixture
def clip(empty_scene, gen):
    clip = h.load_clip(gen)
    assert bpy.ops.videomocap.actor_add(name="athlete") == {'FINISHED'}
    return clip


def _face(uv):
    """Nose, eyes, ears near the head (they map to none of our points)."""
    head, neck = uv[P["head"]], uv[P["neck"]]
    c = 0.5 * (head + neck)
    return {"nose": c + (2, 1), "left_eye": c + (3, -1), "right_eye": c + (-1, -1),
            "left_ear": c + (5, 0), "right_ear": c + (-3, 0)}


def coco_keypoints(uv, order=kp.COCO_17, visibility=2):
    """COCO ``[x, y, v] * 17`` from true pixels (pixel-index convention)."""
    face = _face(uv)
    out = []
    for name in order:
        xy = face[name] if name in face else uv[P[_COCO_FROM[name]]]
        out += [float(xy[0] - 0.5), float(xy[1] - 0.5), visibility]
    return out


def body25_keypoints(uv, confidence=0.9):
    face = _face(uv)
    named = {"Nose": face["nose"], "REye": face["right_eye"], "LEye": face["left_eye"],
             "REar": face["right_ear"], "LEar": face["left_ear"]}
    out = []
    for name in kp.BODY_25:
        if name in _BODY25_FROM:
            xy = uv[P[_BODY25_FROM[name]]]
        elif name in named:
            xy = named[name]
        else:  # small toes, heels: near the ankle
            xy = uv[P["ankle.L" if name.startswith("L") else "ankle.R"]] + (4, 6)
        out += [float(xy[0] - 0.5), float(xy[1] - 0.5), confidence]
    return out


def coco_file(gen, path, frames=FRAMES, width=h.WIDTH, per_person=None):
    doc = {"images": [], "annotations": [],
           "categories": [{"id": 1, "name": "person", "keypoints": list(kp.COCO_17),
                           "skeleton": []}]}
    for i, f in enumerate(frames):
        doc["images"].append({"id": 100 + i, "file_name": f"frame_{f:04d}.png",
                              "width": width, "height": h.HEIGHT})
        keypoints = coco_keypoints(h.true_uv(gen, f))
        if per_person is not None:
            keypoints = keypoints[:3 * per_person] + [0.0] * max(0, 3 * per_person - 51)
        doc["annotations"].append({"id": i, "image_id": 100 + i, "category_id": 1,
                                   "keypoints": keypoints, "num_keypoints": 17})
    path.write_text(json.dumps(doc))
    return path


def _marker(clip, point, frame):
    return h.marker_co(clip, "athlete", point, frame)


def _pixels(clip, point, frame):
    x, y, _, _ = _marker(clip, point, frame)
    return np.array([x * h.WIDTH, (1 - y) * h.HEIGHT])


def test_coco_file_gives_the_right_markers_at_the_chosen_frames(clip, gen, tmp_path):
    path = coco_file(gen, tmp_path / "person_keypoints.json")
    assert bpy.ops.videomocap.import_keypoints(filepath=str(path), frame_source='LIST',
                                               frames="16, 30, 45") == {'FINISHED'}
    actor = clip.videomocap.actors[0]
    assert [k.frame for k in actor.keyframes] == list(FRAMES)
    obj = clip.tracking.objects["athlete"]
    unmapped = {"neck", "head", "toe.L", "toe.R"}
    assert {t.name for t in obj.tracks} == set(names.POINTS) - unmapped
    for f in FRAMES:
        uv = h.true_uv(gen, f)
        for p in set(names.POINTS) - unmapped - {"pelvis", "thorax"}:
            np.testing.assert_allclose(_pixels(clip, p, f), uv[P[p]], atol=1e-3, err_msg=p)
            assert _marker(clip, p, f)[3]  # keyed
        # derived: pelvis = middle of the hips in the image (our pelvis is their 3D
        # middle: 0.05 px apart in perspective here), thorax = middle of the shoulders
        np.testing.assert_allclose(_pixels(clip, "pelvis", f),
                                   0.5 * (uv[P["hip.L"]] + uv[P["hip.R"]]), atol=1e-3)
        np.testing.assert_allclose(_pixels(clip, "pelvis", f), uv[P["pelvis"]], atol=0.2)
        np.testing.assert_allclose(_pixels(clip, "thorax", f),
                                   0.5 * (uv[P["shoulder.L"]] + uv[P["shoulder.R"]]), atol=1e-3)
    assert _marker(clip, "knee.L", 17) is None  # only the chosen frames


def test_the_report_says_which_points_have_no_source(clip, gen, tmp_path):
    path = coco_file(gen, tmp_path / "one.json", frames=(30,))
    bpy.context.scene.frame_set(30)
    bpy.ops.videomocap.import_keypoints(filepath=str(path))
    assert kp.COCO.unmapped == ("neck", "head", "toe.L", "toe.R")
    assert kp.OPENPOSE_BODY_25.unmapped == ("neck", "head")
    assert kp.OPENPOSE_18.unmapped == ("neck", "head", "toe.L", "toe.R")
    assert "pelvis <- mean(left_hip, right_hip)" in kp.COCO.describe_map()
    # the report replays the plan's log: check the plan directly
    kset = kp.read_coco(json.loads(path.read_text()), str(path))
    _plan, log = kp.plan_import(kset, [30], h.WIDTH, h.HEIGHT)
    assert ("INFO", "COCO 17 has no source for neck, head, toe.L, toe.R: place them by hand "
            "(Place Joints)") in log


def test_coco_results_list_picks_the_best_or_the_chosen_person(clip, gen, tmp_path):
    uv = h.true_uv(gen, 30)
    other = uv + (40.0, 3.0)
    path = tmp_path / "results.json"
    path.write_text(json.dumps([
        {"image_id": 7, "category_id": 1, "keypoints": coco_keypoints(other), "score": 0.4},
        {"image_id": 7, "category_id": 1, "keypoints": coco_keypoints(uv), "score": 0.95},
    ]))
    bpy.context.scene.frame_set(30)
    assert bpy.ops.videomocap.import_keypoints(filepath=str(path)) == {'FINISHED'}
    np.testing.assert_allclose(_pixels(clip, "knee.R", 30), uv[P["knee.R"]], atol=1e-3)
    assert bpy.ops.videomocap.import_keypoints(filepath=str(path), person=1) == {'FINISHED'}
    np.testing.assert_allclose(_pixels(clip, "knee.R", 30), other[P["knee.R"]], atol=1e-3)


def test_coco_in_the_files_own_keypoint_order_and_low_confidence(clip, gen, tmp_path):
    order = tuple(reversed(kp.COCO_17))
    uv = h.true_uv(gen, 45)
    keypoints = coco_keypoints(uv, order)
    i = order.index("left_knee")
    keypoints[3 * i: 3 * i + 3] = [0, 0, 0]  # not labelled
    path = tmp_path / "reordered.json"
    path.write_text(json.dumps({
        "images": [{"id": 1, "width": h.WIDTH, "height": h.HEIGHT}],
        "annotations": [{"image_id": 1, "category_id": 3, "keypoints": keypoints}],
        "categories": [{"id": 3, "name": "person", "keypoints": list(order)}]}))
    bpy.context.scene.frame_set(45)
    assert bpy.ops.videomocap.import_keypoints(filepath=str(path)) == {'FINISHED'}
    np.testing.assert_allclose(_pixels(clip, "knee.R", 45), uv[P["knee.R"]], atol=1e-3)
    assert _marker(clip, "knee.L", 45) is None


def test_openpose_body25_files_numbered_frames(clip, gen, tmp_path):
    files = []
    for f in FRAMES:
        people = [{"pose_keypoints_2d": body25_keypoints(h.true_uv(gen, f) + 25.0, 0.3)},
                  {"pose_keypoints_2d": body25_keypoints(h.true_uv(gen, f))}]
        path = tmp_path / f"jump_{f - 1:012d}_keypoints.json"  # OpenPose counts from 0
        path.write_text(json.dumps({"version": 1.3, "people": people}))
        files.append(path)
    result = bpy.ops.videomocap.import_keypoints(
        directory=str(tmp_path), files=[{"name": p.name} for p in files],
        frame_source='NUMBERS', frame_offset=1)
    assert result == {'FINISHED'}
    actor = clip.videomocap.actors[0]
    assert [k.frame for k in actor.keyframes] == list(FRAMES)
    obj = clip.tracking.objects["athlete"]
    assert {t.name for t in obj.tracks} == set(names.POINTS) - {"neck", "head"}
    for f in FRAMES:
        uv = h.true_uv(gen, f)  # the confident person, not the one offset by 25 px
        for p in ("pelvis", "thorax", "toe.L", "toe.R", "wrist.R"):
            np.testing.assert_allclose(_pixels(clip, p, f), uv[P[p]], atol=1e-3, err_msg=p)


def test_bad_keypoint_files_are_refused_and_change_nothing(clip, gen, tmp_path):
    bpy.context.scene.frame_set(16)
    good = coco_file(gen, tmp_path / "good.json")
    bpy.ops.videomocap.import_keypoints(filepath=str(good), frame_source='LIST',
                                        frames="1, 2, 3")
    before = h.snapshot(clip)
    n = clip.frame_duration

    def refused(match, **props):
        with pytest.raises(RuntimeError, match=match):
            bpy.ops.videomocap.import_keypoints(**props)
        assert h.snapshot(clip) == before

    # a COCO file whose persons have another joint count (18 keypoints)
    eighteen = coco_file(gen, tmp_path / "eighteen.json", per_person=18)
    refused(r"eighteen.json.annotations\[0\].keypoints: 54 numbers \(18 keypoints\); COCO 17 "
            r"has 17 keypoints", filepath=str(eighteen), frame_source='LIST', frames="16,30,45")
    doc = json.loads(good.read_text())
    doc["categories"][0]["keypoints"].append("left_big_toe")
    declared = tmp_path / "declared18.json"
    declared.write_text(json.dumps(doc))
    refused("person category has 18 keypoints", filepath=str(declared),
            frame_source='LIST', frames="16,30,45")
    # detections made on frames of another size
    wide = coco_file(gen, tmp_path / "wide.json", width=640)
    refused(r"is 640x180 but the clip is 320x180", filepath=str(wide), frame_source='LIST',
            frames="16,30,45")
    # frames that do not fit
    refused("3 image", filepath=str(good), frame_source='LIST', frames="16, 30")
    refused(f"frame {n + 1} is outside the clip", filepath=str(good), frame_source='LIST',
            frames=f"16, 30, {n + 1}")
    refused("holds 3 images", filepath=str(good))  # the current frame takes one image
    refused("outside the clip", filepath=str(good), frame_source='NUMBERS', frame_offset=0)
    # not keypoints at all
    junk = tmp_path / "junk.json"
    junk.write_text('{"annotations": ')
    refused("junk.json: not JSON", filepath=str(junk))
    junk.write_text(json.dumps({"hello": 1}))
    refused("not COCO-style keypoints", filepath=str(junk))
    op = tmp_path / "op_000000000001_keypoints.json"
    op.write_text(json.dumps({"people": [{"pose_keypoints_2d": [1.0] * 60}]}))
    refused("OpenPose BODY_25 has 75", filepath=str(op))
    refused("cannot read", filepath=str(tmp_path / "missing.json"))


def test_parse_frames():
    assert kp.parse_frames("1, 5-7 10", 20) == [1, 5, 6, 7, 10]
    for text, match in (("0", "outside"), ("4-2", "backwards"), ("a", "not a frame"),
                        ("3, 3", "twice")):
        with pytest.raises(kp.KeypointError, match=match):
            kp.parse_frames(text, 20)
