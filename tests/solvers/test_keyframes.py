"""Keyframe stage (paper §4): energies, exact recovery, bad inputs, the result document.

The scenes are built here from the skeleton model and written as captures by
``solvers.scenes.make_capture`` (the annotator the benchmarks use), so every
test runs the real parser, the real solver and, for the command line, the real
entry point.  About 20 s in all.
"""

import copy
import dataclasses
import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from solvers import names, scenes
from solvers.formats import DocumentError, load_result, parse_capture
from solvers.keyframes.camera import CameraModel
from solvers.keyframes.energy import Energy, Weights
from solvers.keyframes.fit import fk_points, fk_with_jacobian
from solvers.keyframes.pipeline import solve_keyframes
from solvers.keyframes.problem import BONE_GROUP, HINT_CHILD_FARTHER, HINT_CHILD_NEARER, build_problem
from solvers.keyframes.signs import build_points
from solvers.keyframes.solve import SOLE_WARN_DEPTH_M, solve_problem
from solvers.log import Cancelled, Log
from solvers.skeleton import (DOF_INDEX, DOF_LOWER, DOF_NAMES, DOF_UPPER, N_DOFS, default_bone_lengths,
                              default_sole_heights, forward_kinematics)
from solvers.skeleton.definition import standing_height

REPO = Path(__file__).resolve().parents[2]
P = names.POINT_INDEX
B = names.BONE_INDEX
_D = np.deg2rad
# joint ranges (degrees) of the random key poses; .L ranges are mirrored to .R
RANGES = {
    "back.flex": (-5, 30), "back.bend": (-10, 10), "back.twist": (-20, 20),
    "neck.flex": (-10, 30), "neck.bend": (-10, 10), "neck.twist": (-30, 30), "head.nod": (-15, 15),
    "clavicle.L.elevate": (0, 20), "clavicle.L.protract": (-10, 10),
    "humerus.L.flex": (-40, 110), "humerus.L.abduct": (5, 70), "humerus.L.twist": (-30, 30),
    "radius.L.flex": (15, 120),
    "femur.L.flex": (-20, 80), "femur.L.abduct": (-5, 20), "femur.L.twist": (-15, 15),
    "tibia.L.flex": (15, 100), "metatarsal.L.dorsiflex": (-40, 0), "metatarsal.L.toe_out": (-10, 15),
}
LEVEL = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])


def _random_q(rng):
    q = np.zeros(N_DOFS)
    for n, (lo, hi) in RANGES.items():
        q[DOF_INDEX[n]] = _D(rng.uniform(lo, hi))
        if ".L" in n:
            q[DOF_INDEX[n.replace(".L", ".R")]] = _D(rng.uniform(lo, hi))
    q[DOF_INDEX["root.yaw"]] = rng.uniform(-np.pi, np.pi)
    q[DOF_INDEX["root.pitch"]] = _D(rng.uniform(-8, 8))
    q[DOF_INDEX["root.roll"]] = _D(rng.uniform(-4, 4))
    q[0:2] = rng.uniform(-0.3, 0.3, 2)
    return q


def _on_ground(q, L, soles):
    X = forward_kinematics(q, L)
    lift = min(X[P[p], 2] - soles[p.split(".")[0]] for p in names.FOOT_CONTACT_POINTS)
    q = q.copy()
    q[2] -= lift
    return q


def well_posed_scene(K=6, seed=0, distance=4.5, focal=1100.0, cam_height=1.0, size=(1280, 720),
                     min_deg=12.0):
    """Random key poses the noise-free data determine, seen by a level static camera.

    Every keyframe has a foot on the ground; no bone is within ``min_deg`` of
    the image plane (each direction hint then picks one of the two depths);
    the bone lengths are the anthropometric defaults and ``height_m`` their
    standing height.  Keyframes alternate with filler frames lifted off the
    ground so that no contact spans two keyframes.

    Returns
    -------
    motion, camera, keyframes
    """
    rng = np.random.default_rng(seed)
    L = default_bone_lengths(1.75)
    soles = default_sole_heights(1.75)
    W, H = size
    C = np.array([0.0, -distance, cam_height])
    t = -LEVEL @ C
    qs = []
    while len(qs) < K:
        q = _on_ground(_random_q(rng), L, soles)
        Xc = forward_kinematics(q, L) @ LEVEL.T + t
        d = Xc[[P[b] for _, b in names.BONE_ENDS.values()]] - Xc[[P[a] for a, _ in names.BONE_ENDS.values()]]
        if np.min(np.abs(np.degrees(np.arcsin(d[:, 2] / np.linalg.norm(d, axis=1))))) >= min_deg:
            qs.append(q)
    Q = []
    for i, q in enumerate(qs):
        Q.append(q)
        if i + 1 < len(qs):
            f = q.copy()
            f[2] += 0.5
            Q.append(f)
    Q = np.array(Q)
    X = forward_kinematics(Q, L)
    contacts = {p: np.abs(X[:, P[p], 2] - soles[p.split(".")[0]]) < 1e-9 for p in names.FOOT_CONTACT_POINTS}
    motion = scenes.Motion("well_posed", 30.0, X, Q, L, soles, contacts, 70.0,
                           standing_height(L, soles["ankle"]))
    F = len(Q)
    cam = scenes.CameraTrack(W, H, np.full(F, focal), np.array([W / 2.0, H / 2.0]), np.tile(LEVEL, (F, 1, 1)),
                             np.tile(t, (F, 1)), "static")
    return motion, cam, list(range(1, F + 1, 2))


def capture_of(motion, camera, keyframes, pose_prior="minimal", **options):
    # the scenes know how precise their annotations are: exact ones get no pose prior
    options.setdefault("declare_noise", True)
    doc, truth = scenes.make_capture(motion, camera, keyframes=keyframes, **options)
    # random key poses are not the everyday motion the learnt prior expects
    if pose_prior is not None:
        for actor in doc["actors"]:
            actor["pose_prior"] = pose_prior
    return doc, truth


@pytest.fixture(scope="module")
def scene():
    return well_posed_scene(K=6, seed=0)


@pytest.fixture(scope="module")
def known_doc(scene):
    m, cam, kf = scene
    return capture_of(m, cam, kf, extrinsics="static", known_focal=True)


# ---------------------------------------------------------------------------
# the energy and its derivatives


@pytest.mark.parametrize("known_pose,known_focal,lift", [(True, True, False), (True, False, False),
                                                          (False, False, False), (True, True, True)])
def test_normal_equations_match_finite_differences(scene, known_pose, known_focal, lift):
    """Gradient of the energy (all terms, both camera kinds, a footwear lift on the
    soles' prior) against central differences."""
    m, cam, kf = scene
    doc, truth = capture_of(m, cam, kf[:3], noise_px=1.0,
                            extrinsics="static" if known_pose else "none", known_focal=known_focal)
    if lift:   # without a height, the lifted soles' centre rides on the solve's scale
        doc["actors"][0]["footwear_lift_m"] = {"ankle": 0.03, "toe": 0.02}
        doc["actors"][0]["height_m"] = None
    doc["actors"][0]["contacts"] += [
        {"kind": "fixed", "point": "wrist.L", "start": kf[0], "end": kf[2]},
        {"kind": "distance", "points": ["wrist.L", "wrist.R"], "start": kf[0], "end": kf[2]}]
    pb = build_problem(parse_capture(doc))
    cm = CameraModel(pb.K, pb.R, pb.t, pb.focal, pb.principal)
    e = Energy(pb, cm, Weights(hint=0.05), 0.3, 0.0, focal0=1000.0)
    rng = np.random.default_rng(3)
    q = truth.q[[truth.index(f) for f in pb.frames]] + rng.normal(0.0, 0.05, (pb.K, N_DOFS))
    cam_params = ([np.log(1050.0)] if cm.free_focal else []) + ([0.05, 0.02, 1.05] if cm.free_pose else [])
    s = np.concatenate([np.log(default_bone_lengths()[[list(BONE_GROUP).index(g) for g in range(10)]]) + 0.02,
                        cam_params, [0.07, 0.025], [0.01], [0.3]])
    if not known_pose:
        # the world of the parametrised camera: put the poses in front of it
        R = cm.evaluate(s[e.layout.cam])[0][0]
        Xc = np.einsum("ab,kjb->kja", cam.R[0], fk_points(q, np.exp(s[:10])[BONE_GROUP])) + cam.t[0]
        world = Xc @ R + np.array([0.0, 0.0, 1.05])
        from solvers.skeleton.ik import inverse_kinematics
        q = inverse_kinematics(world)

    def cost(x):
        qq = x[:pb.K * N_DOFS].reshape(pb.K, N_DOFS)
        ss = x[pb.K * N_DOFS:]
        return e.cost(fk_points(qq, np.exp(ss[:10])[BONE_GROUP]), ss)

    L = np.exp(s[:10])[BONE_GROUP]
    X, J = fk_with_jacobian(q, L)
    dXds = np.zeros((pb.K, 54, e.layout.n))
    JL = J[:, :, N_DOFS:] * L
    for g in range(10):
        dXds[:, :, g] = JL[:, :, BONE_GROUP == g].sum(axis=-1)
    c, grad, A = e.normal_equations(X, J[:, :, :N_DOFS], dXds, s)
    x = np.concatenate([q.ravel(), s])
    assert c == pytest.approx(cost(x), rel=1e-12)
    h = 1e-6
    num = np.array([(cost(x + h * d) - cost(x - h * d)) / (2 * h) for d in np.eye(len(x))])
    assert np.allclose(grad, num, rtol=1e-5, atol=1e-4 * np.abs(num).max())
    assert np.allclose(A, A.T)
    # the priors' rows alone: the image rows' gradient would hide an error in them
    _, Jp = e.prior_terms(s)
    num_p = np.array([(e.prior_terms(s + h * d, jac=False)[0] - e.prior_terms(s - h * d, jac=False)[0]) / (2 * h)
                      for d in np.eye(len(s))]).T
    assert np.allclose(Jp, num_p, rtol=1e-6, atol=1e-6)
    assert np.linalg.eigvalsh(A).min() > -1e-6 * np.abs(A).max()


def test_casadi_points_agree_with_numpy_forward_kinematics():
    rng = np.random.default_rng(0)
    q = np.clip(rng.normal(0.0, 0.4, (5, N_DOFS)), DOF_LOWER, DOF_UPPER)
    L = default_bone_lengths(1.6)
    assert np.allclose(fk_points(q, L), forward_kinematics(q, L), atol=1e-12)


# ---------------------------------------------------------------------------
# exact recovery


def _tibia_seen_too_long(code):
    """One pose whose tibia is seen 5 % longer than its length, hinted ``code``."""
    rays = np.zeros((1, len(names.POINTS), 3))
    rays[..., 2] = 1.0
    rays[0, :, 0] = np.linspace(-0.1, 0.1, len(names.POINTS))
    knee, ankle = names.POINT_INDEX["knee.L"], names.POINT_INDEX["ankle.L"]
    rays[0, knee, :2] = [0.05, 0.0]
    rays[0, ankle, :2] = [0.05, 0.42 * 1.05 / 4.0]     # 4 m away: 5 % longer than 0.42 m
    observed = np.ones((1, len(names.POINTS)), bool)
    L = np.asarray(default_bone_lengths(), float)
    L[names.BONE_INDEX["tibia.L"]] = 0.42
    codes = np.zeros((1, len(names.BONES)), int)
    codes[0, names.BONE_INDEX["tibia.L"]] = code
    choice = np.ones((1, len(names.BONES)), np.int8)
    out = []
    for honour in (False, True):
        X = build_points(rays, observed, np.array([4.0]), L, codes, choice, 0.02, honour_hints=honour)[0]
        out.append(X[0, ankle, 2] - X[0, knee, 2])
    return out


@pytest.mark.parametrize("code", [HINT_CHILD_FARTHER, HINT_CHILD_NEARER])
def test_start_keeps_the_hinted_side_of_a_bone_seen_too_long(code):
    # both roots merge at the ray's point nearest the knee, here 5 cm nearer
    # than the knee (perspective): on the wrong side of "parent_closer".  The
    # start of step 2 must lie on the hint's side, clear of the parallel band,
    # or the stiff hinge holds it at dZ = 0
    free_dz, start_dz = _tibia_seen_too_long(code)
    assert free_dz < -0.04
    assert np.sign(start_dz) == code and abs(start_dz) > 0.02


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_exact_recovery_known_camera(seed):
    """Noise-free, well-posed keyframes come back to a millimetre, lengths too."""
    m, cam, kf = well_posed_scene(K=6, seed=seed)
    doc, truth = capture_of(m, cam, kf, extrinsics="static", known_focal=True)
    sol = solve_problem(build_problem(parse_capture(doc)))
    G = truth.points[[truth.index(f) for f in kf]]
    assert np.abs(sol.points - G).max() < 1e-3
    assert np.abs(sol.lengths - truth.lengths).max() < 1e-3
    assert sol.diagnostics["status"] == "converged"
    assert sol.diagnostics["reprojection_px_mean"] < 0.01


def test_noise_degrades_gracefully(scene):
    m, cam, kf = scene
    doc, truth = capture_of(m, cam, kf, extrinsics="static", known_focal=True, noise_px=1.0, seed=4)
    sol = solve_problem(build_problem(parse_capture(doc)))
    G = truth.points[[truth.index(f) for f in kf]]
    assert np.linalg.norm(sol.points - G, axis=-1).mean() < 0.05
    # as many joint angles as image coordinates: the images are fitted almost exactly
    assert sol.diagnostics["reprojection_px_mean"] < 1.0


def test_unknown_static_camera_finds_a_level_ground(scene):
    """World of an unknown static camera: gravity-aligned, feet on z = 0, camera pose estimated."""
    m, cam, kf = scene
    doc, truth = capture_of(m, cam, kf, extrinsics="none", known_focal=True)
    sol = solve_problem(build_problem(parse_capture(doc)))
    d = sol.diagnostics
    assert d["ground"]["mode"] == "plane"
    # the camera looks level, at about its real height
    R = sol.R[0]
    C = -R.T @ sol.t[0]
    assert abs(np.degrees(np.arcsin(R[2, 2]))) < 2.0            # optical axis horizontal
    assert abs(R[0, 2]) < 0.03                                  # no roll: image x horizontal
    assert C[2] == pytest.approx(1.0, abs=0.1)
    # the contact soles are on the ground
    for c in parse_capture(doc).actors[0].contacts:
        for f in c.frames:
            if f in kf:
                k = kf.index(f)
                sole = sol.soles[0 if c.point.startswith("ankle") else 1]
                assert sol.points[k, P[c.point], 2] - sole == pytest.approx(0.0, abs=0.02)
    # the pose shapes match after a similarity transform
    G = truth.points[[truth.index(f) for f in kf]].reshape(-1, 3)
    X = sol.points.reshape(-1, 3)
    assert _similarity_error(G, X) < 0.12


def test_a_measured_world_up_sets_the_unknown_cameras_tilt_and_roll(scene):
    """camera.world_up (e.g. from horizontal scene lines) centres the tilt and roll priors:
    the solve follows a measurement 3 degrees off the truth, held to 0.1 degree, rather than
    the contacts."""
    m, cam, kf = scene
    doc, truth = capture_of(m, cam, kf, extrinsics="none", known_focal=True, noise_px=1.0, seed=2)
    up_true = cam.R[0] @ [0.0, 0.0, 1.0]
    a = np.deg2rad(3.0)
    tip = np.array([[1.0, 0.0, 0.0], [0.0, np.cos(a), -np.sin(a)], [0.0, np.sin(a), np.cos(a)]])
    given = tip @ up_true
    doc["camera"]["world_up"] = {"direction": given.tolist(), "sigma_deg": 0.1}
    sol = solve_problem(build_problem(parse_capture(doc)))
    up = sol.R[0] @ [0.0, 0.0, 1.0]
    assert np.degrees(np.arccos(np.clip(up @ given, -1, 1))) < 0.3
    assert sol.diagnostics["ground"]["mode"] == "world_up"
    assert "tilt and roll from the measured world up (±0.1°)" in sol.diagnostics["ground"]["message"]
    assert not any("level camera" in w for w in sol.diagnostics["warnings"])
    # no contact at all: the measured up still sets the tilt, the lowest foot the height
    nc = copy.deepcopy(doc)
    nc["camera"]["world_up"] = {"direction": up_true.tolist(), "sigma_deg": 0.1}
    for actor in nc["actors"]:
        actor["contacts"] = []
    sol = solve_problem(build_problem(parse_capture(nc)))
    up = sol.R[0] @ [0.0, 0.0, 1.0]
    assert np.degrees(np.arccos(np.clip(up @ up_true, -1, 1))) < 0.3
    assert sol.diagnostics["ground"]["mode"] == "world_up_no_contact"
    assert any("mark ground contacts for the camera's height" in w for w in sol.diagnostics["warnings"])
    # without it the contacts decide, near the truth
    del doc["camera"]["world_up"]
    sol = solve_problem(build_problem(parse_capture(doc)))
    up = sol.R[0] @ [0.0, 0.0, 1.0]
    assert np.degrees(np.arccos(np.clip(up @ given, -1, 1))) > 1.5


def _similarity_error(A, B):
    ma, mb = A.mean(0), B.mean(0)
    U, S, Vt = np.linalg.svd((A - ma).T @ (B - mb))
    D = np.eye(3)
    D[2, 2] = np.sign(np.linalg.det(U @ Vt))
    R = U @ D @ Vt
    s = np.trace(np.diag(S) @ D) / np.sum((B - mb) ** 2)
    return float(np.linalg.norm(s * (B - mb) @ R.T + ma - A, axis=1).mean())


# ---------------------------------------------------------------------------
# the result: exactly the skeleton model, in the spec's world


def test_result_is_the_skeleton_model(known_doc):
    doc, truth = known_doc
    capture = parse_capture(doc)
    result = solve_keyframes(capture, Log())
    a = result.actors[0]
    assert list(a.frames) == capture.actors[0].keyframes
    assert a.dof_names == list(DOF_NAMES)
    L = np.array([a.bone_lengths_m[b] for b in names.BONES])
    # symmetric lengths, points = forward kinematics of the dofs, pelvis between the hips
    for left, right in names.SYMMETRIC_PAIRS:
        assert a.bone_lengths_m[left] == a.bone_lengths_m[right]
    assert np.abs(forward_kinematics(a.dof_values, L) - a.joints_world).max() < 1e-9
    mid = 0.5 * (a.joints_world[:, P["hip.L"]] + a.joints_world[:, P["hip.R"]])
    assert np.abs(mid - a.joints_world[:, P["pelvis"]]).max() < 1e-9
    assert np.all(a.dof_values >= DOF_LOWER - 1e-9) and np.all(a.dof_values <= DOF_UPPER + 1e-9)
    assert np.allclose(a.root_position, a.joints_world[:, P["pelvis"]])
    d = a.diagnostics
    for key in ("status", "message", "timings_s", "reprojection_px_mean", "reprojection_px_per_frame",
                "scale_source", "ambiguous_bones", "warnings"):
        assert key in d
    assert d["status"] == "converged" and d["scale_source"] == "height_m"
    assert set(a.extra["sole_heights_m"]) == {"ankle", "toe"}
    assert result.camera.focal_px == pytest.approx(truth.camera.focal_px[0])


def test_unknown_camera_result_carries_the_estimate(scene):
    m, cam, kf = scene
    doc, _ = capture_of(m, cam, kf, extrinsics="none", known_focal=False)
    result = solve_keyframes(parse_capture(doc), Log())
    c = result.camera
    assert c.focal_px is not None and c.focal_px > 0
    assert list(c.extrinsics) == ["static"]
    R, t = c.extrinsics["static"]
    assert np.allclose(R @ R.T, np.eye(3), atol=1e-9)
    a = result.actors[0]
    Xc = a.joints_world @ R.T + t
    uv = c.focal_px * Xc[..., :2] / Xc[..., 2:] + c.principal_px
    assert np.nanmean(np.linalg.norm(uv - _annotated(doc, kf), axis=-1)) == pytest.approx(
        a.diagnostics["reprojection_px_mean"], rel=1e-6)


def _annotated(doc, kf):
    out = np.full((len(kf), 18, 2), np.nan)
    for o in doc["actors"][0]["observations"]:
        if o["frame"] in kf and o["source"] == "key":
            out[kf.index(o["frame"]), P[o["point"]]] = o["uv"]
    return out


def test_command_line_writes_the_keyframes(tmp_path, known_doc):
    doc, _ = known_doc
    src = tmp_path / "capture.json"
    src.write_text(json.dumps(doc))
    out = tmp_path / "result.json"
    r = subprocess.run([sys.executable, "-m", "solvers", "reconstruct", str(src), "-o", str(out),
                        "--stage", "keyframes"], cwd=REPO, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    result = load_result(out)
    assert list(result.actors[0].frames) == doc["actors"][0]["keyframes"]
    assert result.actors[0].diagnostics["status"] == "converged"


def test_cancellation_stops_the_solve(known_doc):
    doc, _ = known_doc
    with pytest.raises(Cancelled):
        solve_keyframes(parse_capture(doc), Log(cancel=lambda: True))


# ---------------------------------------------------------------------------
# bad input: a clear error, or a warning in the diagnostics


def test_keyframe_with_too_few_points_is_rejected(known_doc):
    doc = copy.deepcopy(known_doc[0])
    f = doc["actors"][0]["keyframes"][1]
    keep = {"pelvis", "thorax", "head", "knee.L"}
    doc["actors"][0]["observations"] = [o for o in doc["actors"][0]["observations"]
                                        if o["frame"] != f or o["point"] in keep]
    with pytest.raises(DocumentError, match=rf"keyframe {f} has 4 annotated points.*at least 5"):
        build_problem(parse_capture(doc))


def test_collinear_points_are_rejected(known_doc):
    doc = copy.deepcopy(known_doc[0])
    f = doc["actors"][0]["keyframes"][2]
    for i, o in enumerate(o for o in doc["actors"][0]["observations"] if o["frame"] == f):
        o["uv"] = [400.0 + 10 * i, 300.0 + 5 * i]
    with pytest.raises(DocumentError, match=rf"keyframe {f}: all .* on one line"):
        build_problem(parse_capture(doc))


def test_contradictory_pelvis_hints_are_rejected(known_doc):
    doc = copy.deepcopy(known_doc[0])
    f = str(doc["actors"][0]["keyframes"][0])
    doc["actors"][0]["bone_directions"][f].update({"pelvis.L": "parent_closer", "pelvis.R": "parent_closer"})
    with pytest.raises(DocumentError, match=r"pelvis.L.*pelvis.R.*midpoint of the hips"):
        build_problem(parse_capture(doc))


def test_hint_contradicting_the_images_is_reported(known_doc):
    doc = copy.deepcopy(known_doc[0])
    kf = doc["actors"][0]["keyframes"]
    pb = build_problem(parse_capture(doc))
    # the most foreshortened femur of the keyframes, said to be parallel to the image
    truth = known_doc[1]
    G = truth.points[[truth.index(f) for f in kf]]
    Xc = np.einsum("ab,kjb->kja", pb.R[0], G) + pb.t[0]
    dz = np.abs(Xc[:, P["knee.L"], 2] - Xc[:, P["hip.L"], 2])
    k = int(np.argmax(dz))
    assert dz[k] > 0.15
    doc["actors"][0]["bone_directions"][str(kf[k])]["femur.L"] = "parallel"
    sol = solve_problem(build_problem(parse_capture(doc)))
    assert any(f"keyframe {kf[k]}: femur.L is hinted \"parallel\"" in w for w in sol.diagnostics["warnings"])


def test_missing_contact_point_is_reported(known_doc):
    doc = copy.deepcopy(known_doc[0])
    a = doc["actors"][0]
    c = a["contacts"][0]
    gone = [o for o in a["observations"] if o["point"] == c["point"] and c["start"] <= o["frame"] <= c["end"]]
    assert gone
    a["observations"] = [o for o in a["observations"] if o not in gone]
    pb = build_problem(parse_capture(doc))
    assert any(f"{c['point']} is not annotated at keyframe" in w for w in pb.warnings)
    sol = solve_problem(pb)
    assert any("is not annotated at keyframe" in w for w in sol.diagnostics["warnings"])


def test_unobservable_focal_length_is_reported():
    """A far camera with a long lens is nearly orthographic: the focal length cannot be told."""
    m, cam, kf = well_posed_scene(K=6, seed=1, distance=40.0, focal=9000.0)
    doc, _ = capture_of(m, cam, kf, extrinsics="none", known_focal=False)
    sol = solve_problem(build_problem(parse_capture(doc)))
    warn = [w for w in sol.diagnostics["warnings"] if w.startswith("focal length")]
    assert warn and "orthographic" in warn[0] and "camera.focal_px" in warn[0]
    assert sol.diagnostics["focal_rel_std"] > 0.05


def test_unobservable_scale_is_reported(scene):
    m, cam, kf = scene
    doc, _ = capture_of(m, cam, kf, extrinsics="none", known_focal=True, known_height=False)
    sol = solve_problem(build_problem(parse_capture(doc)))
    assert sol.diagnostics["scale_source"].startswith("default adult proportions")
    assert any("height_m" in w for w in sol.diagnostics["warnings"])


def test_second_actor_uses_the_first_actors_camera(scene):
    m, cam, kf = scene
    doc, _ = capture_of(m, cam, kf[:4], extrinsics="none", known_focal=False)
    twin = copy.deepcopy(doc["actors"][0])
    twin["name"] = "twin"
    doc["actors"].append(twin)
    log = Log()
    result = solve_keyframes(parse_capture(doc), log)
    a, b = result.actors
    # the same images seen by the same camera: the same poses in the same world,
    # up to what the images leave free (the twin's depths are solved with the
    # first actor's camera as known)
    assert np.linalg.norm(a.joints_world - b.joints_world, axis=-1).mean() < 0.02
    assert np.abs(a.joints_world - b.joints_world).max() < 0.06
    assert any("the other actors use it" in text for _, text in log.messages)


def test_pose_prior_keeps_noise_out_of_the_pose():
    """With 2 px of annotation noise the prior on head, neck, spine and thigh twist
    (the default for hand-placed points) beats trusting the points exactly."""
    m = scenes.procedural_walk(seed=3)
    cam = scenes.static_camera(m, 1280, 720, azimuth_deg=40.0)
    err = {}
    for sigma in (None, 0.0):
        e = []
        for seed in range(3):
            doc, truth = scenes.make_capture(m, cam, keyframes=8, noise_px=2.0, seed=seed,
                                             extrinsics="static", known_focal=True)
            if sigma is not None:
                doc["actors"][0]["annotation_sigma_px"] = sigma
            problem = build_problem(parse_capture(doc))
            assert problem.annotation_sigma_px == (2.0 if sigma is None else sigma)
            sol = solve_problem(problem)
            G = truth.points[[truth.index(f) for f in problem.frames]]
            e.append(np.linalg.norm(sol.points - G, axis=-1).mean())
        err[sigma] = float(np.mean(e))
    assert err[None] < 0.85 * err[0.0]


def test_hinted_bones_are_kept_off_the_hinge():
    """A bone hinted "parent_closer" / "child_closer" is not "parallel": with 2 px of
    noise the solve lays some such bones flat at dZ = 0 when the hint only gives the
    sign, and keeps every one at least ``hint_margin`` deep with the default weights,
    closer to the truth."""
    m = scenes.procedural_walk(seed=3)
    cam = scenes.static_camera(m, 1280, 720, azimuth_deg=40.0)
    ends = np.array([(P[a], P[b]) for a, b in names.BONE_ENDS.values()])
    flat, err = {}, {}
    for margin in (0.0, Weights().hint_margin):
        e, f = [], []
        for seed in range(3):
            doc, truth = scenes.make_capture(m, cam, keyframes=8, noise_px=2.0, seed=seed,
                                             extrinsics="static", known_focal=True)
            pb = build_problem(parse_capture(doc))
            sol = solve_problem(pb, weights=Weights(hint_margin=margin))
            dz = np.einsum("ka,kba->kb", pb.R[:, 2], sol.points[:, ends[:, 1]] - sol.points[:, ends[:, 0]])
            hinted = (pb.hints == HINT_CHILD_FARTHER) | (pb.hints == HINT_CHILD_NEARER)
            f.append(float(np.abs(dz[hinted]).min()))
            G = truth.points[[truth.index(fr) for fr in pb.frames]]
            e.append(np.linalg.norm(sol.points - G, axis=-1).mean())
        flat[margin], err[margin] = min(f), float(np.mean(e))
    assert Weights().hint_margin == Weights().parallel_m == 0.02
    assert flat[0.0] < 0.005
    assert flat[0.02] > 0.0195
    assert err[0.02] < err[0.0]


def test_unknown_focal_length_is_fitted_without_the_hint_margin():
    """The margin trades with the focal length through the perspective, so the focal
    length comes from the steps that use the hints' signs only (then it is held)."""
    m = scenes.procedural_walk(seed=3)
    cam = scenes.static_camera(m, 1280, 720, azimuth_deg=40.0)
    doc, _ = scenes.make_capture(m, cam, keyframes=8, noise_px=2.0, seed=0, extrinsics="none", known_focal=False)
    pb = build_problem(parse_capture(doc))
    a = solve_problem(pb)
    b = solve_problem(pb, weights=Weights(hint_margin=0.0))
    assert a.focal[0] == b.focal[0]
    assert not np.allclose(a.points, b.points, atol=1e-3)


def test_unknown_focal_length_is_held_at_its_first_guess_and_reported():
    """With noisy points an unknown focal length is held at its first guess (1.1 x the
    longer image side) whatever the pose prior, and a warning says it is not a measurement."""
    m = scenes.procedural_walk(seed=3)
    cam = scenes.static_camera(m, 1280, 720, azimuth_deg=40.0)
    doc, truth = scenes.make_capture(m, cam, keyframes=8, noise_px=2.0, seed=0, extrinsics="none",
                                     known_focal=False)
    sols = {}
    for prior in ("learnt", "minimal"):
        doc["actors"][0]["pose_prior"] = prior
        sols[prior] = solve_problem(build_problem(parse_capture(doc)))
    learnt, minimal = sols["learnt"], sols["minimal"]
    assert learnt.focal[0] == minimal.focal[0] == pytest.approx(1.1 * 1280, rel=1e-12)
    assert not np.allclose(learnt.points, minimal.points, atol=1e-2)
    warn = [w for w in learnt.diagnostics["warnings"] if w.startswith("focal length")]
    assert len(warn) == 1
    assert "not measured: held at its first guess, 1408 px" in warn[0] and "camera.focal_px" in warn[0]
    assert re.search(r"a \d+ mm lens in full-frame terms", warn[0])


def test_given_sole_heights_place_an_actor_in_platform_shoes():
    """Platform soles lift the feet 6 cm: left to the anthropometric default, the
    contacts put the body 20 cm off along the rays; given (``sole_heights_m``, as a
    user who knows the footwear), the solve keeps them and the poses."""
    m = scenes.procedural_walk(seed=3)
    P3 = m.points.copy()
    P3[..., 2] += 0.06
    m = dataclasses.replace(m, points=P3, q=None, sole_heights={k: v + 0.06 for k, v in m.sole_heights.items()},
                            height_m=m.height_m + 0.06)
    cam = scenes.static_camera(m, 1280, 720, azimuth_deg=40.0)
    err, soles = {}, {}
    for given in (False, True):
        doc, truth = scenes.make_capture(m, cam, keyframes=8, noise_px=2.0, seed=0, extrinsics="static",
                                         known_focal=True, known_soles=given)
        assert ("sole_heights_m" in doc["actors"][0]) == given
        pb = build_problem(parse_capture(doc))
        sol = solve_problem(pb)
        G = truth.points[[truth.index(f) for f in pb.frames]]
        err[given] = float(np.linalg.norm(sol.points - G, axis=-1).mean())
        soles[given] = sol.soles
    assert err[False] > 0.10 and err[True] < 0.05
    assert np.abs(soles[True] - [m.sole_heights["ankle"], m.sole_heights["toe"]]).max() < 0.01


def test_a_camera_that_sees_the_feet_at_a_grazing_angle_says_the_soles_decide_the_depth(shod_walker):
    """A walker in shoes 3 cm above the bare-foot estimate, seen from 10 m and 0.9 m up:
    1 cm of sole moves the feet 12 cm along the rays and the images do not measure the
    soles, so the key poses land far off and the solve says why and what to enter; with
    the soles given it does not warn and lands near; from the usual 1.2 m at framing
    distance the same shoes cost less than the warning's threshold and it stays quiet."""
    m = shod_walker
    out = {}
    for far in (True, False):
        cam = scenes.static_camera(m, 1280, 720, azimuth_deg=40.0, distance=10.0 if far else None,
                                   height_m=0.9 if far else 1.2)
        for given in (False, True):
            doc, truth = scenes.make_capture(m, cam, keyframes=8, noise_px=2.0, seed=0, extrinsics="static",
                                             known_focal=True, known_soles=given)
            sol = solve_problem(build_problem(parse_capture(doc)))
            G = truth.points[[truth.index(f) for f in sol.frames]]
            warned = [w for w in sol.diagnostics["warnings"] if w.startswith("sole heights not measured")]
            out[far, given] = (float(np.linalg.norm(sol.points - G, axis=-1).mean()), warned, sol.diagnostics)
    err, warned, d = out[True, False]
    assert len(warned) == 1 and err > 0.12
    threshold = SOLE_WARN_DEPTH_M / Weights().sole          # metres along the ray per metre of sole
    assert d["sole_depth_per_m"] > threshold and d["sole_std_m"][0] > 0.8 * Weights().sole
    per_cm = re.search(r"1 cm of sole height moves the actor (\d+) cm", warned[0])
    assert per_cm and int(per_cm.group(1)) == round(d["sole_depth_per_m"])
    assert "sole_heights_m" in warned[0] and "Heel and Ball Height" in warned[0]
    err_given, warned_given, d_given = out[True, True]
    assert not warned_given and err_given < 0.5 * err and "sole_depth_per_m" not in d_given
    assert not out[False, False][1] and out[False, False][2]["sole_depth_per_m"] < threshold


def test_a_footwear_lift_puts_a_shod_walker_where_his_soles_would(shod_walker):
    """From the usual camera (1.2 m up at framing distance) a walker in 3 cm shoes
    is 9 cm off on bare-foot soles and gets no warning (the view does not let one
    sigma of sole move him 10 cm).  Said to wear shoes (``footwear_lift_m``, no
    heights measured) the solve lands within 1 cm of his measured soles' result
    and estimates the soles within 1 cm."""
    m = shod_walker
    cam = scenes.static_camera(m, 1280, 720, azimuth_deg=40.0)
    err, soles = {}, {}
    for variant in ("bare", "lift", "given"):
        doc, truth = scenes.make_capture(m, cam, keyframes=8, noise_px=2.0, seed=0, extrinsics="static",
                                         known_focal=True, known_soles=variant == "given")
        if variant == "lift":
            doc["actors"][0]["footwear_lift_m"] = {"ankle": 0.03, "toe": 0.03}
        sol = solve_problem(build_problem(parse_capture(doc)))
        G = truth.points[[truth.index(f) for f in sol.frames]]
        err[variant] = float(np.linalg.norm(sol.points - G, axis=-1).mean())
        soles[variant] = sol.soles
        if variant == "bare":
            assert not [w for w in sol.diagnostics["warnings"] if w.startswith("sole heights")]
    true_soles = [m.sole_heights["ankle"], m.sole_heights["toe"]]
    assert err["bare"] > 0.06 and err["lift"] < err["given"] + 0.01 and err["lift"] < 0.5 * err["bare"]
    assert np.abs(soles["lift"] - true_soles).max() < 0.01 < np.abs(soles["bare"] - true_soles).max()


def test_a_lift_is_held_on_the_bare_foot_default_at_a_given_height(shod_walker):
    """With the height given, a lifted sole is the bare-foot default at that height
    plus the lift, held as firmly as a measured one; without it, it is left to the
    solve's scale (NaN, the lift kept); a measured sole is never lifted."""
    m = shod_walker
    cam = scenes.static_camera(m, 1280, 720, azimuth_deg=40.0)
    doc, _ = scenes.make_capture(m, cam, keyframes=4, noise_px=2.0, seed=0, extrinsics="static", known_focal=True)
    a = doc["actors"][0]
    a["footwear_lift_m"] = {"ankle": 0.03, "toe": 0.02}
    pb = build_problem(parse_capture(doc))
    bare = default_sole_heights(a["height_m"])
    assert pb.sole_heights == pytest.approx([bare["ankle"] + 0.03, bare["toe"] + 0.02])
    assert pb.sole_lift == pytest.approx([0.03, 0.02])
    a["footwear_lift_m"], a["sole_heights_m"] = {"ankle": 0.03}, {"toe": 0.045}
    pb = build_problem(parse_capture(doc))
    assert pb.sole_heights == pytest.approx([bare["ankle"] + 0.03, 0.045]) and pb.sole_lift[1] == 0
    a["height_m"] = None
    pb = build_problem(parse_capture(doc))
    assert np.isnan(pb.sole_heights[0]) and pb.sole_heights[1] == 0.045 and pb.sole_lift[0] == 0.03


def test_the_soles_warning_asks_a_shod_actor_for_measured_heights(shod_walker):
    """Where the soles decide the depth, a footwear lift still leaves them a guess:
    the warning asks for the measured heel and ball heights, not for Shoes."""
    m = shod_walker
    cam = scenes.static_camera(m, 1280, 720, azimuth_deg=40.0, distance=10.0, height_m=0.9)
    doc, _ = scenes.make_capture(m, cam, keyframes=8, noise_px=2.0, seed=0, extrinsics="static", known_focal=True)
    doc["actors"][0]["footwear_lift_m"] = {"ankle": 0.03, "toe": 0.03}
    sol = solve_problem(build_problem(parse_capture(doc)))
    warned = [w for w in sol.diagnostics["warnings"] if w.startswith("sole heights not measured")]
    assert len(warned) == 1
    assert "estimate for the footwear's lift" in warned[0] and "measure the actor's shoes" in warned[0]
    assert "Shoes button" not in warned[0]


def test_a_keyframe_far_off_its_annotations_is_reported():
    """Two joints clicked on each other's places at one keyframe: no skeleton fits
    there, and the diagnostics name that keyframe as the worst (its neighbours,
    tied to it by the stationary feet, may follow)."""
    m = scenes.procedural_walk(seed=3)
    cam = scenes.static_camera(m, 1280, 720, azimuth_deg=40.0)
    doc, _ = scenes.make_capture(m, cam, keyframes=8, noise_px=2.0, seed=0, extrinsics="static",
                                 known_focal=True)
    a = doc["actors"][0]
    sol = solve_problem(build_problem(parse_capture(doc)))
    assert not any("misses the annotated points" in w for w in sol.diagnostics["warnings"])
    k = a["keyframes"][3]
    obs = {(o["point"], o["frame"]): o for o in a["observations"]}
    wl, ar = obs[("wrist.L", k)], obs[("ankle.R", k)]
    wl["uv"], ar["uv"] = ar["uv"], wl["uv"]
    sol = solve_problem(build_problem(parse_capture(doc)))
    miss = [w for w in sol.diagnostics["warnings"] if "misses the annotated points" in w]
    assert len(miss) == 1
    px = {int(f): float(v) for f, v in re.findall(r"(\d+) \((\d+) px\)", miss[0].split(":")[0])}
    assert k in px and px[k] == max(px.values())
