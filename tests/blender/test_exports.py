"""Exports (CSV, OpenSim .mot/.sto/.xml, BVH through Blender) and retargeting onto
Rigify and Mixamo armatures."""

import importlib.util
import math
import xml.etree.ElementTree as ET
from pathlib import Path

import addon_utils
import bpy
import numpy as np
import pytest

_spec = importlib.util.spec_from_file_location(
    "_vm_test_load", Path(__file__).resolve().parents[1] / "helpers" / "load.py")
load = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(load)
synthetic = load.helper("synthetic_result")
br = load.helper("blender_result")

from videomocap.solvers import names  # noqa: E402
from videomocap.videomocap_addon import exports, retarget  # noqa: E402

N_FRAMES = 40
FPS = 30
EVALDATA = Path(__file__).resolve().parents[3] / "shared" / "evaldata" / "opensim"


result_operators = br.result_operators  # autouse: registers the result operators


@pytest.fixture
def imported(tmp_path):
    assert bpy.ops.wm.read_homefile(use_empty=True) == {"FINISHED"}
    bpy.context.scene.render.fps = FPS
    bpy.context.scene.render.fps_base = 1.0
    doc = synthetic.make_result_doc(n_frames=N_FRAMES, actors=("athlete", "coach"))
    assert br.import_file(br.write_doc(tmp_path / "r.json", doc)) == {"FINISHED"}
    return doc["actors"][0]


def _activate(obj):
    for o in bpy.context.view_layer.objects:
        o.select_set(False)
    obj.select_set(True)
    bpy.context.view_layer.objects.active = obj


# ---------------------------------------------------------------- CSV

def test_csv_parses_back(imported, tmp_path):
    path = tmp_path / "loads.csv"
    # two actors are imported: without a selection the operator is greyed out
    _activate(bpy.data.objects["coach"])
    bpy.context.view_layer.objects.active = None
    assert not bpy.ops.videomocap.export_forces_csv.poll()
    _activate(bpy.data.objects["athlete force toe.L"])   # an arrow picks its actor
    assert bpy.ops.videomocap.export_forces_csv(filepath=str(path)) == {"FINISHED"}
    table = exports.read_loads_csv(str(path))
    frames = imported["frames"]
    assert np.array_equal(table["frame"], frames)
    assert np.allclose(table["time_s"], (np.array(frames) - 1) / FPS)
    for contact in imported["contact_forces"]:
        p = contact["point"]
        idx = [frames.index(f) for f in contact["frames"]]
        assert table[f"{p}.in_contact"][idx].all()
        assert table[f"{p}.in_contact"].sum() == len(idx)
        got = np.stack([table[f"{p}.force_{a}_N"] for a in "xyz"], axis=1)
        assert np.allclose(got[idx], contact["force"], rtol=1e-6, atol=1e-3)
        assert np.allclose(np.delete(got, idx, axis=0), 0.0)
        pos = np.stack([table[f"{p}.position_{a}_m"] for a in "xyz"], axis=1)
        assert np.allclose(pos[idx], contact["position"], atol=1e-6)
    values = np.array(imported["torques"]["values"])
    for j, dof in enumerate(imported["torques"]["names"]):
        assert np.allclose(table[f"{dof}_Nm"], values[:, j], atol=1e-4)


def test_export_needs_a_result_and_names_the_problem(tmp_path):
    assert bpy.ops.wm.read_homefile(use_empty=True) == {"FINISHED"}
    assert not bpy.ops.videomocap.export_forces_csv.poll()
    assert not bpy.ops.videomocap.export_opensim.poll()
    assert not bpy.ops.videomocap.export_bvh.poll()
    doc = synthetic.make_result_doc(n_frames=5, actors=("athlete",))
    assert br.import_file(br.write_doc(tmp_path / "r.json", doc)) == {"FINISHED"}
    with pytest.raises(RuntimeError, match="actor: No imported result of actor 'nobody'"):
        bpy.ops.videomocap.export_forces_csv(filepath=str(tmp_path / "x.csv"), actor="nobody")


# ---------------------------------------------------------------- OpenSim

def test_opensim_files_parse_back_with_y_up(imported, tmp_path):
    _activate(bpy.data.objects["athlete"])
    path = tmp_path / "athlete.mot"
    assert bpy.ops.videomocap.export_opensim(filepath=str(path)) == {"FINISHED"}
    header, labels, data = exports.read_storage(str(path))
    assert header["version"] == "1" and header["inDegrees"] == "no"
    assert int(header["nRows"]) == N_FRAMES == data.shape[0]
    assert int(header["nColumns"]) == len(labels) == data.shape[1]
    assert labels[0] == "time" and np.allclose(data[:, 0], (np.array(imported["frames"]) - 1) / FPS)
    col = {n: data[:, k] for k, n in enumerate(labels)}
    frames = imported["frames"]
    forces = {c["point"]: c for c in imported["contact_forces"]}
    C = exports.OPENSIM_FROM_WORLD
    for prefix, side in (("R_", "R"), ("L_", "L")):
        v = np.stack([col[f"{prefix}ground_force_v{a}"] for a in "xyz"], axis=1)
        p = np.stack([col[f"{prefix}ground_force_p{a}"] for a in "xyz"], axis=1)
        t = np.stack([col[f"{prefix}ground_torque_{a}"] for a in "xyz"], axis=1)
        total = np.zeros((len(frames), 3))
        moment = np.zeros((len(frames), 3))
        for point in (f"ankle.{side}", f"toe.{side}"):
            c = forces[point]
            idx = [frames.index(f) for f in c["frames"]]
            total[idx] += c["force"]
            moment[idx] += np.cross(c["position"], c["force"])
        # OpenSim is Y up: the vertical force is the world's z
        assert np.allclose(v, total @ C.T, rtol=1e-6, atol=1e-3)
        assert np.allclose(v[:, 1], total[:, 2], rtol=1e-6, atol=1e-3)
        loaded = total[:, 2] > 1.0
        assert loaded.any() and (~loaded).any()
        # centre of pressure on the ground, free moment vertical, loads equivalent
        assert np.allclose(p[loaded, 1], 0.0, atol=1e-6)
        assert np.allclose(t[loaded][:, [0, 2]], 0.0, atol=1e-3)
        assert np.allclose(np.cross(p, v) + t, moment @ C.T, rtol=1e-5, atol=1e-2)
        assert np.allclose(v[~loaded], 0.0)

    sto = tmp_path / "athlete_moments.sto"
    header, labels, data = exports.read_storage(str(sto))
    assert labels == ["time"] + [f"{n}_moment" for n in imported["torques"]["names"]]
    assert np.allclose(data[:, 1:], imported["torques"]["values"], atol=1e-4)

    tree = ET.parse(tmp_path / "athlete_grf.xml")
    loads = tree.getroot().find("ExternalLoads")
    assert loads.find("datafile").text == "athlete.mot"
    identifiers = {f.find("force_identifier").text: f.find("applied_to_body").text
                   for f in loads.iter("ExternalForce")}
    assert identifiers == {"R_ground_force_v": "calcn_r", "L_ground_force_v": "calcn_l"}
    for f in loads.iter("ExternalForce"):
        for tag, axes in (("force_identifier", "xyz"), ("point_identifier", "xyz"),
                          ("torque_identifier", "xyz")):
            stem = f.find(tag).text
            assert all(stem + a in col for a in axes)


def test_torques_low_passed_on_request_forces_untouched(imported, tmp_path):
    """Low-pass Torques: the moments written are the solved ones through a zero-lag
    4th-order Butterworth (checked against scipy directly); the ground reactions are
    the same bytes; a cut-off at half the frame rate is refused."""
    from scipy.signal import butter, filtfilt
    _activate(bpy.data.objects["athlete"])
    raw, filt = tmp_path / "raw.mot", tmp_path / "filt.mot"
    assert bpy.ops.videomocap.export_opensim(filepath=str(raw)) == {"FINISHED"}
    assert bpy.ops.videomocap.export_opensim(filepath=str(filt), torque_lowpass_hz=6.0) == {"FINISHED"}
    assert raw.read_text().replace("raw.mot", "") == filt.read_text().replace("filt.mot", "")
    _, _, a = exports.read_storage(str(tmp_path / "raw_moments.sto"))
    _, _, b = exports.read_storage(str(tmp_path / "filt_moments.sto"))
    bb, aa = butter(2, 6.0 / (FPS / 2))
    assert np.allclose(b[:, 1:], filtfilt(bb, aa, a[:, 1:], axis=0), atol=1e-3)
    assert np.abs(b[:, 1:] - a[:, 1:]).max() > 0.1
    csv_path = tmp_path / "filt.csv"
    assert bpy.ops.videomocap.export_forces_csv(filepath=str(csv_path), torque_lowpass_hz=6.0) == {"FINISHED"}
    table = exports.read_loads_csv(str(csv_path))
    first = imported["torques"]["names"][0]
    assert np.allclose(table[f"{first}_Nm"], b[:, 1], atol=1e-3)
    with pytest.raises(RuntimeError, match="torque low-pass: 15 Hz must be between 0 and half"):
        bpy.ops.videomocap.export_opensim(filepath=str(tmp_path / "x.mot"), torque_lowpass_hz=15.0)
    assert not (tmp_path / "x.mot").exists()


def test_axis_conversion_is_a_proper_rotation():
    C = exports.OPENSIM_FROM_WORLD
    assert np.allclose(C @ C.T, np.eye(3)) and np.linalg.det(C) == pytest.approx(1.0)
    assert np.allclose(C @ [0, 0, 1], [0, 1, 0])     # up -> OpenSim +Y
    assert np.allclose(C @ [0, -1, 0], [1, 0, 0])    # actor's forward at rest -> +X
    assert np.allclose(C @ [-1, 0, 0], [0, 0, 1])    # actor's right -> +Z


@pytest.mark.parametrize("name, rows, columns", [
    ("gait2354_walk/subject01_walk1_grf.mot", 1501, 19),
    ("rajagopal_run/grf_run.mot", 5091, 19),
])
def test_reader_reads_real_opensim_files(name, rows, columns):
    path = EVALDATA / name
    if not path.is_file():
        pytest.skip("shared/evaldata is not available")
    header, labels, data = exports.read_storage(str(path))
    assert data.shape == (rows, columns) and len(labels) == columns and labels[0] == "time"
    assert any(lab.endswith("ground_force_vy") for lab in labels)


# ---------------------------------------------------------------- BVH

def test_bvh_round_trip_through_blender(imported, tmp_path):
    arm = bpy.data.objects["athlete"]
    _activate(arm)
    path = tmp_path / "athlete.bvh"
    assert bpy.ops.videomocap.export_bvh(filepath=str(path)) == {"FINISHED"}
    assert bpy.context.scene.frame_current == 1  # restored
    text = path.read_text()
    assert f"Frames: {N_FRAMES}" in text and "JOINT femur.L" in text
    assert bpy.ops.import_anim.bvh(filepath=str(path), axis_forward='Y', axis_up='Z',
                                   rotate_mode='NATIVE', use_fps_scale=False,
                                   update_scene_fps=False, update_scene_duration=False,
                                   frame_start=imported["frames"][0]) == {"FINISHED"}
    back = next(o for o in bpy.data.objects if o.type == 'ARMATURE' and o.get("videomocap_actor") is None)
    X = np.array(imported["joints_world"])
    err = 0.0
    for i in (0, 13, N_FRAMES - 1):
        bpy.context.scene.frame_set(imported["frames"][i])
        for bone, (a, b) in names.BONE_ENDS.items():
            pb = back.pose.bones[bone]
            err = max(err, np.abs(np.array(back.matrix_world @ pb.head) - X[i, names.POINT_INDEX[a]]).max())
            if not back.data.bones[bone].children:
                # leaf bones end at the BVH's End Site: the to-point
                err = max(err, np.abs(np.array(back.matrix_world @ pb.tail)
                                      - X[i, names.POINT_INDEX[b]]).max())
    assert err < 1e-3, f"{err * 1000:.3f} mm"


# ---------------------------------------------------------------- retarget

def _direction(obj, pb):
    h = np.array(obj.matrix_world @ pb.head)
    t = np.array(obj.matrix_world @ pb.tail)
    return (t - h) / np.linalg.norm(t - h), h


def _angle_deg(u, v):
    return math.degrees(math.atan2(np.linalg.norm(np.cross(u, v)), float(np.dot(u, v))))


def _check_retarget(target, mapping, actor_doc, frames_idx, scale):
    source = bpy.data.objects["athlete"]
    X = np.array(actor_doc["joints_world"])
    pelvis_rest = np.array(source.matrix_world @ source.data.bones["back"].head_local)
    hips = next(t for t, s in mapping.items() if s == retarget.ROOT)
    hips_rest = np.array(target.matrix_world @ target.data.bones[hips].head_local)
    worst = 0.0
    for i in frames_idx:
        bpy.context.scene.frame_set(actor_doc["frames"][i])
        for tname, sname in mapping.items():
            if sname == retarget.ROOT:
                continue
            a, b = names.BONE_ENDS[sname]
            want = X[i, names.POINT_INDEX[b]] - X[i, names.POINT_INDEX[a]]
            got, _ = _direction(target, target.pose.bones[tname])
            worst = max(worst, _angle_deg(got, want))
        _, head = _direction(target, target.pose.bones[hips])
        expected = hips_rest + scale * (X[i, names.POINT_INDEX["pelvis"]] - pelvis_rest)
        assert np.allclose(head, expected, atol=1e-4)
    assert worst < 0.05, f"worst bone direction error {worst:.4f} deg"


def test_retarget_onto_a_rigify_metarig(imported):
    addon_utils.enable("rigify", default_set=True)
    try:
        bpy.context.view_layer.objects.active = None
        assert bpy.ops.object.armature_human_metarig_add() == {"FINISHED"}
        rig = bpy.context.active_object
        assert rig.pose.bones["shoulder.L"].rotation_mode == 'YXZ'   # an Euler bone
        _activate(bpy.data.objects["athlete"])
        rig.select_set(True)
        bpy.context.view_layer.objects.active = rig
        assert bpy.ops.videomocap.retarget(preset='AUTO', translation_scale=1.1) == {"FINISHED"}
        assert rig.pose.bones["shoulder.L"].rotation_mode == 'YXZ'   # the rig is unchanged
        mapping, preset = retarget.resolve_map("AUTO", [b.name for b in rig.data.bones])
        assert preset == "RIGIFY" and mapping["thigh.L"] == "femur.L"
        assert rig.animation_data.action.get("videomocap_retarget") == "athlete"
        _check_retarget(rig, mapping, imported, [0, 11, 29], 1.1)
    finally:
        addon_utils.disable("rigify", default_set=True)


def _mixamo_rig(prefix="mixamorig1:"):
    """A Mixamo-named T-pose armature as FBX import makes it: object rotated 90 deg
    about X and scaled 0.01, bones in centimetres, Y up."""
    world = {  # name: (head, tail, parent), metres, world, T-pose facing -Y
        "Hips": ((0, 0, 1.0), (0, 0, 1.1), None),
        "Spine": ((0, 0, 1.1), (0, 0, 1.22), "Hips"),
        "Spine1": ((0, 0, 1.22), (0, 0, 1.34), "Spine"),
        "Spine2": ((0, 0, 1.34), (0, 0, 1.46), "Spine1"),
        "Neck": ((0, 0, 1.46), (0, -0.01, 1.56), "Spine2"),
        "Head": ((0, -0.01, 1.56), (0, -0.01, 1.75), "Neck"),
        "LeftUpLeg": ((0.09, 0, 0.95), (0.09, 0.0, 0.52), "Hips"),
        "LeftLeg": ((0.09, 0.0, 0.52), (0.09, 0.02, 0.09), "LeftUpLeg"),
        "LeftFoot": ((0.09, 0.02, 0.09), (0.09, -0.1, 0.02), "LeftLeg"),
        "LeftToeBase": ((0.09, -0.1, 0.02), (0.09, -0.16, 0.0), "LeftFoot"),
        "LeftShoulder": ((0.05, 0, 1.42), (0.16, 0, 1.44), "Spine2"),
        "LeftArm": ((0.16, 0, 1.44), (0.44, 0, 1.44), "LeftShoulder"),
        "LeftForeArm": ((0.44, 0, 1.44), (0.7, 0, 1.44), "LeftArm"),
        "LeftHand": ((0.7, 0, 1.44), (0.78, 0, 1.44), "LeftForeArm"),
    }
    for n in [n for n in world if n.startswith("Left")]:
        h, t, p = world[n]
        world[n.replace("Left", "Right")] = ((-h[0], h[1], h[2]), (-t[0], t[1], t[2]),
                                             p.replace("Left", "Right"))
    data = bpy.data.armatures.new("Armature")
    rig = bpy.data.objects.new("Armature", data)
    bpy.context.scene.collection.objects.link(rig)
    rig.rotation_euler = (math.pi / 2, 0, 0)
    rig.scale = (0.01, 0.01, 0.01)
    bpy.context.view_layer.update()
    inv = np.linalg.inv(np.array(rig.matrix_world))
    _activate(rig)
    bpy.ops.object.mode_set(mode='EDIT')
    for n, (h, t, _) in world.items():
        eb = data.edit_bones.new(prefix + n)
        eb.head = (inv @ np.array([*h, 1.0]))[:3].tolist()
        eb.tail = (inv @ np.array([*t, 1.0]))[:3].tolist()
        eb.roll = 0.3 * len(n) % 1.0   # arbitrary rolls: the retarget must not care
    for n, (_, _, p) in world.items():
        if p:
            data.edit_bones[prefix + n].parent = data.edit_bones[prefix + p]
    bpy.ops.object.mode_set(mode='OBJECT')
    rig.pose.bones[prefix + "LeftForeArm"].rotation_mode = 'XYZ'
    rig.pose.bones[prefix + "RightUpLeg"].rotation_mode = 'ZXY'
    return rig


def test_retarget_onto_a_mixamo_armature(imported):
    rig = _mixamo_rig()
    old = bpy.data.actions.new("user's walk")
    rig.animation_data_create().action = old
    _activate(bpy.data.objects["athlete"])
    rig.select_set(True)
    bpy.context.view_layer.objects.active = rig
    assert bpy.ops.videomocap.retarget(preset='MIXAMO') == {"FINISHED"}
    mapping, preset = retarget.resolve_map("MIXAMO", [b.name for b in rig.data.bones])
    assert mapping["mixamorig1:LeftUpLeg"] == "femur.L" and len(mapping) == 16
    # the user's previous action is kept in the file
    assert old.name in bpy.data.actions and old.use_fake_user
    source = bpy.data.objects["athlete"]
    pelvis_rest_z = (source.matrix_world @ source.data.bones["back"].head_local).z
    _check_retarget(rig, mapping, imported, [0, 9, 33], 1.0 / pelvis_rest_z)
    # retargeting again replaces our own action instead of piling up actions
    n_actions = len(bpy.data.actions)
    assert bpy.ops.videomocap.retarget(preset='MIXAMO') == {"FINISHED"}
    assert len(bpy.data.actions) == n_actions


def test_retarget_poll_explains(imported):
    _activate(bpy.data.objects["athlete"])
    assert not bpy.ops.videomocap.retarget.poll()   # the active armature is the result itself
    bpy.context.view_layer.objects.active = None
    assert not bpy.ops.videomocap.retarget.poll()
    with pytest.raises(ValueError, match="none of the MIXAMO bone names"):
        retarget.resolve_map("MIXAMO", ["Bone", "Bone.001"])
