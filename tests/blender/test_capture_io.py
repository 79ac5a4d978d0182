"""Registration, and capture -> clip tracks -> capture round trips (several
actors, keyed / tracked / dragged markers, lens distortion, static and moving
cameras), through the functions and through the operators."""

import copy
import json

import bpy
import cv2
import numpy as np
import pytest

from videomocap.solvers import names
from videomocap.videomocap_addon import capture_io, conversions as conv

W, H, N_FRAMES = 320, 240, 30


@pytest.fixture
def clip(addon, empty_scene, tmp_path):
    path = str(tmp_path / "clip.avi")
    writer = cv2.VideoWriter(path, cv2.VideoWriter_fourcc(*"MJPG"), 25, (W, H))
    for _ in range(N_FRAMES):
        writer.write(np.zeros((H, W, 3), np.uint8))
    writer.release()
    clip = bpy.data.movieclips.load(path)
    cam = clip.tracking.camera
    cam.sensor_width = 36.0
    cam.focal_length_pixels = 350.0
    cam.distortion_model = 'BROWN'
    cam.brown_k1, cam.brown_k2, cam.brown_p2 = -0.08, 0.01, 0.0005
    empty_scene.active_clip = clip
    return clip


def _actor(rng, name, points, keyframes, mass, height):
    observations = []
    for frame in range(1, N_FRAMES + 1):
        for point in points:
            if rng.random() < 0.2:
                continue  # occluded
            source = "key" if frame in keyframes else ("drag" if rng.random() < 0.1 else "track")
            uv = rng.uniform((10, 10), (W - 10, H - 10))
            o = {"point": point, "frame": frame, "uv": uv.tolist(), "source": source}
            if source == "track" and rng.random() < 0.5:
                o["weight"] = round(float(rng.uniform(0.2, 0.9)), 3)  # the tracker's confidence
            observations.append(o)
    return {
        "name": name, "mass_kg": mass, "height_m": height, "keyframes": keyframes,
        "observations": observations,
        "bone_directions": {str(keyframes[0]): {"femur.L": "parent_closer",
                                                "tibia.R": "parallel"},
                            str(keyframes[-1]): {"radius.L": "child_closer"}},
        "contacts": [{"kind": "ground", "point": "toe.L", "start": 1, "end": 12},
                     {"kind": "distance", "points": ["wrist.L", "wrist.R"], "start": 1,
                      "end": N_FRAMES},
                     {"kind": "fixed", "point": "wrist.R", "start": 5, "end": 9}],
        "track_points": [p for p in names.POINTS if p in points],
        "annotation_sigma_px": 1.5,
        "pose_prior": "minimal" if name == "coach" else "learnt",
        **({"footwear_lift_m": {"ankle": 0.03, "toe": 0.025}} if name == "coach"
           else {"sole_heights_m": {"ankle": 0.125, "toe": 0.02}}),
    }


def _document(camera):
    rng = np.random.default_rng(11)
    return {
        "format": "videomocap.capture/1",
        "video": {"path": "clip.avi", "width": W, "height": H, "fps": 25.0,
                  "frame_start": 1, "frame_end": N_FRAMES},
        "camera": camera,
        "actors": [_actor(rng, "athlete", names.POINTS, [1, 10, N_FRAMES], 82.5, 1.84),
                   _actor(rng, "coach", names.POINTS[:9], [1, N_FRAMES], 70.0, None)],
    }


def _moving_camera(zoom=False):
    rng = np.random.default_rng(2)
    extrinsics = {}
    for f in range(1, N_FRAMES + 1):
        r = cv2.Rodrigues(np.array([1.5, 0.1 * np.sin(f / 5), 0.05 * f]))[0]
        extrinsics[str(f)] = {"R": r.tolist(), "t": (rng.normal(size=3) + [0, 1, 5]).tolist()}
    camera = {"focal_px": 400.0, "principal_px": [162.0, 118.0], "extrinsics": extrinsics}
    if zoom:
        camera["focal_px_per_frame"] = {str(f): 400.0 + 5 * f for f in range(1, N_FRAMES + 1)}
        camera["focal_px"] = 405.0
    return camera


def _assert_same(a, b, path="doc"):
    """Documents equal, numbers to 1e-3 (markers are float32 in Blender)."""
    if isinstance(a, dict):
        assert set(a) == set(b), f"{path}: keys {sorted(set(a) ^ set(b))}"
        for k in a:
            _assert_same(a[k], b[k], f"{path}.{k}")
    elif isinstance(a, list):
        assert len(a) == len(b), f"{path}: {len(a)} != {len(b)} items"
        for i, (x, y) in enumerate(zip(a, b)):
            _assert_same(x, y, f"{path}[{i}]")
    elif isinstance(a, float) or isinstance(b, float):
        assert a == pytest.approx(b, abs=1e-3), path
    else:
        assert a == b, path


def test_register_unregister(addon):
    assert hasattr(bpy.types.Scene, "videomocap") and hasattr(bpy.types.MovieClip, "videomocap")
    for op in ("export_capture", "import_capture", "actor_add", "item_add", "item_remove"):
        assert hasattr(bpy.ops.videomocap, op)
    panel = bpy.types.VIDEOMOCAP_PT_actors
    assert (panel.bl_space_type, panel.bl_region_type, panel.bl_category) == \
        ('CLIP_EDITOR', 'UI', "VideoMocap")
    addon.unregister()
    try:
        assert not hasattr(bpy.types.Scene, "videomocap")
        assert not hasattr(bpy.types, "VIDEOMOCAP_PT_actors")
    finally:
        addon.register()
    assert bpy.context.scene.videomocap.friction_mu == pytest.approx(0.8)


@pytest.mark.parametrize("camera", [
    {"focal_px": None, "principal_px": [160.0, 120.0]},
    {"focal_px": 420.0, "principal_px": [158.0, 121.5]},
    {"focal_px": 420.0, "principal_px": [158.0, 121.5],
     "extrinsics": {"static": {"R": [[1, 0, 0], [0, 0, -1], [0, 1, 0]], "t": [0, 1.2, 4.5]}}},
    _moving_camera(),
    _moving_camera(zoom=True),
], ids=["unknown_focal", "known_focal", "posed", "moving", "zooming"])
def test_capture_tracks_capture_round_trip(clip, camera):
    scene = bpy.context.scene
    doc = capture_io.validate(_document(camera))
    log = capture_io.import_capture(scene, clip, copy.deepcopy(doc))
    assert [level for level, _ in log] == (["INFO"] if "extrinsics" in camera else [])
    assert [a.name for a in clip.videomocap.actors] == ["athlete", "coach"]
    assert {o.name for o in clip.tracking.objects} == {"Camera", "athlete", "coach"}
    coach = clip.tracking.objects["coach"]
    assert {t.name for t in coach.tracks} == set(names.POINTS[:9])
    # marker flags: keyed for "key"/"drag", tracked for "track"; distortion re-applied
    obs = doc["actors"][1]["observations"][0]
    marker = coach.tracks[obs["point"]].markers.find_frame(obs["frame"], exact=True)
    assert marker.is_keyed == (obs["source"] != "track") and not marker.mute
    lens = conv.lens_from_tracking_camera(clip.tracking.camera, W, H)
    np.testing.assert_allclose(marker.co, conv.capture_uv_to_markers([obs["uv"]], W, H, lens)[0],
                               atol=1e-6)
    assert np.linalg.norm(np.array(marker.co) - conv.pixel_to_marker(obs["uv"], W, H)) > 1e-5
    tracked = sum(not m.is_keyed for t in coach.tracks for m in t.markers)
    assert tracked == sum(o["source"] == "track" for o in doc["actors"][1]["observations"])

    again, log = capture_io.export_capture(scene, clip, capture_path=clip.filepath)
    assert [level for level, _ in log] == []
    _assert_same(doc, again)
    if "extrinsics" in camera:
        _assert_blender_sees_as_capture(scene, clip, doc["camera"])


def _assert_blender_sees_as_capture(scene, clip, camera):
    """The imported camera object, as Blender projects it, is the capture's camera."""
    from bpy_extras.object_utils import world_to_camera_view
    from mathutils import Vector

    obj = scene.videomocap.camera_object
    key = "static" if "static" in camera["extrinsics"] else "17"
    scene.frame_set(conv.clip_to_scene_frame(clip, 17))
    pose = camera["extrinsics"][key]
    focal = (camera.get("focal_px_per_frame") or {}).get(key, camera["focal_px"])
    r, t = np.array(pose["R"]), np.array(pose["t"])
    points = (np.array([[0.3, -0.2, 1.0], [-0.5, 0.4, 1.0]]) * [[4], [6]] - t) @ r
    uv, _ = conv.projection(r, t, focal, camera["principal_px"], points)
    seen = [world_to_camera_view(scene, obj, Vector(p)) for p in points]
    np.testing.assert_allclose([(x * W, (1 - y) * H) for x, y, _ in seen], uv, atol=1e-3)


def test_second_import_replaces_tracks_and_mutes_unobserved(clip):
    scene = bpy.context.scene
    doc = capture_io.validate(_document({"focal_px": None}))
    capture_io.import_capture(scene, clip, copy.deepcopy(doc))
    fewer = copy.deepcopy(doc)
    actor = fewer["actors"][0]
    actor["observations"] = [o for o in actor["observations"]
                             if o["point"] != "head" and o["frame"] <= 20]
    actor["keyframes"] = [1, 10, 20]
    for o in actor["observations"]:
        if o["frame"] == 20:
            o["source"] = "key"  # keyed markers on a keyframe are its annotation
            o.pop("weight", None)  # placed points weigh 1 in Blender
    actor["bone_directions"] = {"1": actor["bone_directions"]["1"]}
    fewer = capture_io.validate(fewer)
    capture_io.import_capture(scene, clip, copy.deepcopy(fewer))
    head = clip.tracking.objects["athlete"].tracks["head"]
    assert all(m.mute for m in head.markers)
    again, _ = capture_io.export_capture(scene, clip)
    _assert_same(fewer["actors"], again["actors"])


def test_bad_document_changes_nothing(clip):
    scene = bpy.context.scene
    before = (len(clip.tracking.objects), len(clip.videomocap.actors),
              clip.tracking.camera.focal_length_pixels)
    wrong_size = _document({"focal_px": 999.0})
    wrong_size["video"]["width"] = 640
    with pytest.raises(capture_io.CaptureError, match="video.width"):
        capture_io.import_capture(scene, clip, wrong_size)
    twice = _document({"focal_px": 999.0})
    twice["actors"][1]["name"] = "athlete"
    with pytest.raises(capture_io.CaptureError, match=r"actors\[1\]"):
        capture_io.import_capture(scene, clip, twice)
    bad_point = _document({"focal_px": 999.0})
    bad_point["actors"][0]["observations"][3]["point"] = "elbow"
    with pytest.raises(capture_io.CaptureError, match=r"actors\[0\]\.observations\[3\]"):
        capture_io.import_capture(scene, clip, bad_point)
    assert (len(clip.tracking.objects), len(clip.videomocap.actors),
            clip.tracking.camera.focal_length_pixels) == before


def test_export_errors_name_the_problem(clip):
    scene = bpy.context.scene
    with pytest.raises(capture_io.CaptureError, match="no actors"):
        capture_io.export_capture(scene, clip)
    actor = clip.videomocap.actors.add()
    actor.name = "nobody"
    with pytest.raises(capture_io.CaptureError, match="no tracking object"):
        capture_io.export_capture(scene, clip)
    scene.videomocap.camera_mode = "MOVING"
    clip.tracking.objects.new("nobody")
    with pytest.raises(capture_io.CaptureError, match="solve the camera"):
        capture_io.export_capture(scene, clip)


def test_operators_export_and_import(clip, tmp_path):
    scene = bpy.context.scene
    doc = capture_io.validate(_document({"focal_px": 410.0}))
    capture_io.import_capture(scene, clip, copy.deepcopy(doc))
    out = tmp_path / "capture.json"
    assert bpy.ops.videomocap.export_capture(filepath=str(out)) == {'FINISHED'}
    written = json.loads(out.read_text())
    assert written["video"]["path"] == "clip.avi"  # relative to the capture's folder
    _assert_same(doc["actors"], written["actors"])

    before = [(o.name, len(o.tracks)) for o in clip.tracking.objects]
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({**written, "format": "videomocap.capture/99"}))
    with pytest.raises(RuntimeError, match="format"):
        bpy.ops.videomocap.import_capture(filepath=str(bad))
    bad.write_text('{"format": "videomocap.capture/1", ')
    with pytest.raises(RuntimeError, match="bad.json.*JSON"):
        bpy.ops.videomocap.import_capture(filepath=str(bad))
    wrong = json.loads(out.read_text())
    wrong["actors"][0]["mass_kg"] = -3
    wrong["actors"][1]["name"] = "new person"
    bad.write_text(json.dumps(wrong))
    with pytest.raises(RuntimeError, match=r"actors\[0\]\.mass_kg"):
        bpy.ops.videomocap.import_capture(filepath=str(bad))
    assert [(o.name, len(o.tracks)) for o in clip.tracking.objects] == before
    for actor in list(clip.videomocap.actors):
        clip.videomocap.actors.remove(0)
    assert bpy.ops.videomocap.import_capture(filepath=str(out)) == {'FINISHED'}
    assert [a.name for a in clip.videomocap.actors] == ["athlete", "coach"]

    scene.active_clip = None
    assert not bpy.ops.videomocap.export_capture.poll()
    with pytest.raises(RuntimeError, match="movie clip"):
        bpy.ops.videomocap.export_capture(filepath=str(out))


def test_annotation_operators(clip):
    scene = bpy.context.scene
    assert bpy.ops.videomocap.actor_add() == {'FINISHED'}
    actor = clip.videomocap.actors[0]
    name = actor.name
    assert clip.tracking.objects.get(name) is not None and name != "Camera"
    for frame in (20, 5, 12):
        scene.frame_set(frame)
        bpy.ops.videomocap.item_add(target="KEYFRAME")
    assert [k.frame for k in actor.keyframes] == [5, 12, 20]
    assert bpy.ops.videomocap.item_add(target="KEYFRAME") == {'CANCELLED'}  # frame 12 again
    bpy.ops.videomocap.item_add(target="BONE_DIRECTION")
    bpy.ops.videomocap.item_add(target="BONE_DIRECTION")
    key = actor.keyframes[actor.active_keyframe_index]
    assert [h.bone for h in key.bone_directions] == list(names.BONES[:2])
    bpy.ops.videomocap.item_add(target="CONTACT")
    assert (actor.contacts[0].start, actor.contacts[0].end) == (12, 12)
    bpy.ops.videomocap.item_remove(target="KEYFRAME")
    assert [k.frame for k in actor.keyframes] == [5, 20]
    bpy.ops.videomocap.item_remove(target="ACTOR")
    assert len(clip.videomocap.actors) == 0
    assert clip.tracking.objects.get(name) is not None  # its tracking object is kept


@pytest.mark.parametrize("rotation", [90, 180])
def test_a_phone_s_turned_clip_is_exported_as_this_blender_shows_it(addon, empty_scene, tmp_path, rotation):
    """A movie with a display rotation (a phone's portrait clip is stored on its side with a
    quarter turn): the capture says the turn Blender applied (``video.rotation_deg``: 4.4 on
    turn it, 4.2 and 4.3 do not), and the tracker's frames read with it are Blender's own
    pixels, so the annotations and the tracks are in one image."""
    import importlib.util
    from pathlib import Path

    from videomocap.solvers.formats import parse_capture, validate_video
    from videomocap.solvers.formats.video import video_rotation
    from videomocap.solvers.tracking.video import read_frames
    spec = importlib.util.spec_from_file_location(
        "_vm_test_load", Path(__file__).resolve().parents[1] / "helpers" / "load.py")
    load = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(load)
    lm = load.helper("lens_movie")
    upright = []
    for i in range(N_FRAMES):
        f = np.zeros((H, W, 3), np.uint8)
        f[:60, :60] = 255                 # a white block top-left, a grey one top-right:
        f[:60, -60:] = 120                # no turn or mirror of the frame equals another
        f[-20:, :, 2] = 8 * i
        upright.append(f)
    path = tmp_path / "IMG_0004.MOV"
    path.write_bytes(lm.with_display_rotation(
        lm.write_movie(tmp_path / "stored.mp4", lm.stored_turned(upright, rotation), fps=25.0), rotation))
    clip = bpy.data.movieclips.load(str(path))
    empty_scene.active_clip = clip
    turns = bpy.app.version >= (4, 4, 0)
    shown = (W, H) if turns or rotation == 180 else (H, W)
    assert tuple(clip.size) == shown
    doc = capture_io.validate(_document({"focal_px": None}))
    doc["video"].update(width=shown[0], height=shown[1])
    for a in doc["actors"]:
        a["observations"] = [o for o in a["observations"] if o["uv"][0] < shown[0] and o["uv"][1] < shown[1]]
    capture_io.import_capture(empty_scene, clip, doc)
    out = tmp_path / "capture.json"
    assert bpy.ops.videomocap.export_capture(filepath=str(out)) == {'FINISHED'}
    written = json.loads(out.read_text())
    assert written["video"]["rotation_deg"] == (rotation if turns else 0)
    capture = parse_capture(written, str(tmp_path))
    validate_video(capture)
    image = bpy.data.images.load(str(path))
    blender = (np.array(image.pixels[:]).reshape(image.size[1], image.size[0], 4)[::-1, :, :3] * 255)
    ours = next(read_frames(str(path), 1, 1, shown[0], shown[1], video_rotation(capture)))[1][:, :, ::-1]
    assert ours.shape == blender.shape
    assert np.abs(ours - blender).mean() < 3.0


def test_a_variable_frame_rate_clip_is_warned_of_in_the_camera_panel(addon, empty_scene, tmp_path):
    """A phone's held frame (one frame lasting two): the Camera panel's warnings (and the
    export's) say the rate varies and how to convert; the constant-rate clip has none."""
    import importlib.util
    from pathlib import Path

    from videomocap.videomocap_addon import camera_io
    spec = importlib.util.spec_from_file_location(
        "_vm_test_load", Path(__file__).resolve().parents[1] / "helpers" / "load.py")
    load = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(load)
    lm = load.helper("lens_movie")
    frames = [np.full((H, W, 3), 20 * i, np.uint8) for i in range(4)]
    data = lm.write_movie(tmp_path / "cfr.mp4", frames)
    (tmp_path / "vfr.mp4").write_bytes(lm.with_frame_durations(data, [512, 512, 1024, 512]))
    settings = empty_scene.videomocap
    for name, varies in (("cfr.mp4", False), ("vfr.mp4", True)):
        clip = bpy.data.movieclips.load(str(tmp_path / name))
        said = [m for level, m in camera_io.camera_warnings(empty_scene, clip, settings)
                if "frame rate varies" in m]
        assert bool(said) == varies, said
    assert "33 to 67 ms" in said[0] and "constant rate" in said[0]
