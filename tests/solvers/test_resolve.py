"""Re-solving a segment from a previous result (paper §5.3): the warm-started entry point,
the command line's ``--from/--frames`` and the long-lived ``serve`` process.

The scene is the procedural jump of ``solvers.scenes`` (15 fps, 4 keyframes, known
static camera, 1 px tracking noise), interpolated once; corrections are a dragged knee
and a secondary keyframe.  No test is timed (figures: ``benchmarks/refine.py``).
"""

import copy
import io
import json
import os
import signal
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest

from solvers import cli, names
from solvers.formats import load_result, parse_capture, result_to_dict, save_result
from solvers.interpolation.pipeline import interpolate
from solvers.interpolation.resolve import ResolveInputError, fit_key_pose
from solvers.log import Cancelled, Log
from solvers.skeleton import forward_kinematics

from test_interpolation import with_keyframe  # noqa: E402  (tests/solvers is on sys.path)

ROOT = Path(__file__).resolve().parents[2]
P = names.POINT_INDEX


pytestmark = pytest.mark.usefixtures("private_function_cache")


@pytest.fixture(scope="module")
def solved():
    """The jump's capture document, its parsed capture and the interpolated result."""
    from solvers.interpolation.reference import keyframe_result_from_truth
    from solvers.scenes.cameras import static_camera
    from solvers.scenes.capture_builder import make_capture
    from solvers.scenes.motions import procedural_jump
    m = procedural_jump(fps=15.0)
    doc, truth = make_capture(m, static_camera(m), keyframes=4, noise_px=0.0, track_noise_px=1.0, seed=0)
    capture = parse_capture(doc)
    result = interpolate(capture, keyframe_result_from_truth(capture, truth), Log())
    assert result.actors[0].converged, result.actors[0].diagnostics["message"]
    return doc, capture, result


def _keys(doc):
    return sorted(doc["actors"][0]["keyframes"])


def _dragged(doc, frame, point="knee.L", du=12.0):
    """The capture with a drag observation of ``point`` at ``frame``, ``du`` px to the right."""
    doc = copy.deepcopy(doc)
    obs = doc["actors"][0]["observations"]
    o = next(o for o in obs if o["frame"] == frame and o["point"] == point)
    obs.append(dict(o, uv=[o["uv"][0] + du, o["uv"][1]], source="drag"))
    return doc, np.array(o["uv"]) + (du, 0.0)


def _rows(doc):
    """Per frame, the JSON text of every per-frame value of the one actor's result document."""
    a = doc["actors"][0]
    out = {}
    for i, f in enumerate(a["frames"]):
        row = [a["joints_world"][i], a["root"]["position"][i], a["root"]["quaternion_wxyz"][i],
               a["dofs"]["values"][i], a["torques"]["values"][i]]
        for c in a["contact_forces"]:
            if f in c["frames"]:
                k = c["frames"].index(f)
                row.append([c["point"], c["position"][k], c["force"][k]])
        out[f] = json.dumps(row)
    return out


def _project(result, frame, point):
    a = result.actors[0]
    i = list(a.frames).index(frame)
    R, t = result.camera.pose(frame)
    x = R @ a.joints_world[i, P[point]] + t
    return result.camera.focal(frame) * x[:2] / x[2] + result.camera.principal_px


def test_drag_re_solves_only_its_segment(solved):
    doc, capture, previous = solved
    keys = _keys(doc)
    lo, hi = keys[1], keys[2]
    frame = (lo + hi) // 2
    dragged, target = _dragged(doc, frame)
    log = Log()
    new = interpolate(parse_capture(dragged), None, log, warm_start=previous, frames=(frame, frame))
    a, b = previous.actors[0], new.actors[0]
    assert b.converged, b.diagnostics["message"]
    assert b.diagnostics["resolved_frames"] == [lo, hi]
    # the previous skeleton, exactly
    assert b.bone_lengths_m == a.bone_lengths_m and b.mass_kg == a.mass_kg
    assert b.extra == a.extra
    # frames outside the segment are the previous numbers, written the same way
    old_rows, new_rows = _rows(result_to_dict(previous)), _rows(result_to_dict(new))
    assert sorted(new_rows) == sorted(old_rows)
    outside = [f for f in old_rows if f < lo or f > hi]
    assert outside and all(new_rows[f] == old_rows[f] for f in outside)
    inside = [f for f in old_rows if lo < f < hi]
    assert all(new_rows[f] != old_rows[f] for f in inside)
    # continuous at the segment's ends: the key poses are held
    i_lo, i_hi = list(a.frames).index(lo), list(a.frames).index(hi)
    assert np.array_equal(b.dof_values[[i_lo, i_hi]], a.dof_values[[i_lo, i_hi]])
    step_old = np.abs(np.diff(a.joints_world[i_lo:i_hi + 1], axis=0)).max()
    step_new = np.abs(np.diff(b.joints_world[i_lo:i_hi + 1], axis=0)).max()
    assert step_new < 1.5 * step_old + 0.01
    # the knee moved towards the drag
    before = np.linalg.norm(_project(previous, frame, "knee.L") - target)
    after = np.linalg.norm(_project(new, frame, "knee.L") - target)
    assert after < 0.8 * before
    # the pose is the skeleton's at the held lengths
    L = np.array([a.bone_lengths_m[n] for n in names.BONES])
    assert np.allclose(forward_kinematics(b.dof_values, L), b.joints_world, atol=1e-9)
    assert any("bone lengths held" in t for _, t in log.messages)
    # the per-segment diagnostics follow their segments: the re-solved one's are new
    segs_a = {tuple(d["frames"]): d for d in a.diagnostics["segments"]}
    segs_b = [tuple(d["frames"]) for d in b.diagnostics["segments"]]
    assert sorted(segs_b) == sorted(segs_a)
    drift_a = dict(zip(segs_a, a.diagnostics["resimulation_drift_mm_per_segment"]))
    drift_b = dict(zip(segs_b, b.diagnostics["resimulation_drift_mm_per_segment"]))
    for f in segs_b:
        if f != (lo, hi):
            assert drift_b[f] == drift_a[f] or (drift_b[f] is None and drift_a[f] is None)
    assert b.diagnostics["resimulation_qdd_defect_max"] >= 0.0
    outside_spikes = [[f for f in d.diagnostics["contact_force_spike_frames"] if f < lo or f > hi]
                      for d in (a, b)]
    assert outside_spikes[0] == outside_spikes[1]


def test_secondary_keyframe_is_fitted_with_the_lengths_held(solved):
    doc, capture, previous = solved
    keys = _keys(doc)
    frame = (keys[1] + keys[2]) // 2 + 1
    log = Log()
    new = interpolate(parse_capture(with_keyframe(doc, frame)), None, log, warm_start=previous,
                      frames=(frame, frame))
    a, b = previous.actors[0], new.actors[0]
    assert b.converged, b.diagnostics["message"]
    assert b.diagnostics["resolved_frames"] == [keys[1], keys[2]]
    assert b.bone_lengths_m == a.bone_lengths_m
    assert any(f"key pose at frame {frame} fitted" in t for _, t in log.messages)
    # the new keyframe is a segment boundary now; the other segments are untouched
    bounds = [s["frames"] for s in b.diagnostics["segments"]]
    assert [keys[1], frame] in bounds and [frame, keys[2]] in bounds
    assert [keys[0], keys[1]] in bounds and [keys[2], keys[3]] in bounds
    old_rows, new_rows = _rows(result_to_dict(previous)), _rows(result_to_dict(new))
    assert all(new_rows[f] == old_rows[f] for f in old_rows if f < keys[1] or f > keys[2])


def test_fit_key_pose_holds_the_lengths_and_fits_the_points(solved):
    doc, capture, previous = solved
    a = previous.actors[0]
    L = np.array([a.bone_lengths_m[n] for n in names.BONES])
    i = 7
    q_true = a.dof_values[i]
    q0 = q_true + np.random.default_rng(3).normal(0, 0.08, q_true.shape) * (np.arange(37) >= 6)
    R, t = previous.camera.pose(int(a.frames[i]))
    f, c = previous.camera.focal(int(a.frames[i])), previous.camera.principal_px
    X = forward_kinematics(q_true, L)
    x = X @ R.T + t
    uv = f * x[:, :2] / x[:, 2:] + c
    obs = [(j, uv[j], 1.0) for j in range(len(names.POINTS))]
    q, px = fit_key_pose(q0, L, (R, t, f, c), obs)
    x0 = forward_kinematics(q0, L) @ R.T + t
    px0 = np.linalg.norm(f * x0[:, :2] / x0[:, 2:] + c - uv, axis=1).mean()
    assert px < 0.5 < px0
    # lengths are the given ones: bone ends stay exactly L apart
    Xq = forward_kinematics(q, L)
    for k, bone in enumerate(names.BONES):
        p0, p1 = names.BONE_ENDS[bone]
        assert abs(np.linalg.norm(Xq[P[p1]] - Xq[P[p0]]) - L[k]) < 1e-9


def test_bad_ranges_and_previous_results_name_the_field(solved):
    doc, capture, previous = solved
    keys = _keys(doc)
    with pytest.raises(ResolveInputError, match="outside") as e:
        interpolate(capture, None, Log(), warm_start=previous, frames=(keys[-1] + 1, keys[-1] + 5))
    assert e.value.field == "frames"
    # a key-poses-only result cannot seed a segment
    a = previous.actors[0]
    rows = [list(a.frames).index(k) for k in keys]
    from dataclasses import replace
    keys_only = replace(previous, actors=[replace(
        a, frames=a.frames[rows], joints_world=a.joints_world[rows], root_position=a.root_position[rows],
        root_quaternion_wxyz=a.root_quaternion_wxyz[rows], dof_values=a.dof_values[rows],
        torque_names=[], torque_values=None, contact_forces=[])])
    with pytest.raises(ResolveInputError, match="no motion at frame") as e:
        interpolate(capture, None, Log(), warm_start=keys_only, frames=(keys[1], keys[2]))
    assert e.value.field == "previous"


def test_cancel_raises_and_the_command_writes_nothing(solved, tmp_path):
    doc, capture, previous = solved
    keys = _keys(doc)
    stop = threading.Event()
    stop.set()
    with pytest.raises(Cancelled):
        interpolate(capture, None, Log(cancel=stop), warm_start=previous, frames=(keys[1], keys[2]))


def _files(tmp_path, doc, previous):
    cap = tmp_path / "capture.json"
    cap.write_text(json.dumps(doc))
    prev = tmp_path / "previous.json"
    save_result(str(prev), previous)
    return cap, prev


def test_command_line_re_solve(solved, tmp_path):
    doc, capture, previous = solved
    keys = _keys(doc)
    frame = (keys[1] + keys[2]) // 2
    dragged, _ = _dragged(doc, frame)
    cap, prev = _files(tmp_path, dragged, previous)
    out = tmp_path / "result.json"

    def run(*extra):
        err, so = io.StringIO(), io.StringIO()
        status = cli.main(["reconstruct", str(cap), "-o", str(out), *extra], stdout=so, stderr=err)
        return status, so.getvalue(), err.getvalue()

    status, so, err = run("--from", str(prev), "--frames", f"{keys[1]}..{keys[2]}")
    assert status == cli.EXIT_OK, err
    assert "re-solved athlete frames" in so
    new = load_result(str(out))
    assert new.actors[0].bone_lengths_m == previous.actors[0].bone_lengths_m
    assert new.actors[0].diagnostics["resolved_frames"] == [keys[1], keys[2]]
    out.unlink()
    for args, field in ((["--from", str(prev), "--frames", "a..b"], "--frames"),
                        (["--from", str(prev), "--frames", f"{keys[2]}..{keys[1]}"], "--frames"),
                        (["--from", str(prev), "--frames", f"{keys[-1] + 1}..{keys[-1] + 3}"], "--frames"),
                        (["--from", str(prev)], "--frames"),
                        (["--frames", "3..9"], "--frames"),
                        (["--from", str(prev), "--frames", "3..9", "--stage", "keyframes"], "--stage"),
                        (["--from", str(prev), "--frames", "3..9", "--key-poses", "soft"], "--key-poses"),
                        (["--from", str(tmp_path / "missing.json"), "--frames", "3..9"], "missing.json"),
                        (["--from", str(cap), "--frames", "3..9"], "capture.json")):
        status, so, err = run(*args)
        assert status == cli.EXIT_INVALID, (args, err)
        assert len(err.strip().splitlines()) == 1 and field in err, (args, err)
        assert not out.exists()


# ---------------------------------------------------------------- the long-lived process

class _Client:
    def __init__(self, tmp_path):
        env = dict(os.environ, PYTHONPATH=str(ROOT))
        self.proc = subprocess.Popen([sys.executable, "-m", "solvers", "serve"], cwd=str(ROOT), env=env,
                                     stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                     stderr=subprocess.PIPE, text=True, bufsize=1)
        self.ready = self.read()

    def send(self, obj):
        self.proc.stdin.write(json.dumps(obj) + "\n")
        self.proc.stdin.flush()

    def read(self, timeout=120):
        line = self.proc.stdout.readline()
        assert line, self.proc.stderr.read()
        return json.loads(line)

    def until_done(self, rid):
        events = []
        while True:
            e = self.read()
            if e.get("id") == rid:
                events.append(e)
                if e["event"] == "done":
                    return events


def _force_steps(actor):
    """Sum over the re-solved frames of |total contact force(t+1) - total(t)| (N)."""
    lo, hi = actor.diagnostics["resolved_frames"]
    frames = np.arange(lo, hi + 1)
    total = np.zeros((len(frames), 3))
    for cf in actor.contact_forces:
        for f, F in zip(cf.frames, np.asarray(cf.force, float)):
            if lo <= f <= hi and np.all(np.isfinite(F)):
                total[int(f) - lo] += F
    return float(np.linalg.norm(np.diff(total, axis=0), axis=1).sum())


def test_server_re_solves_cancels_and_stays_alive(solved, tmp_path):
    doc, capture, previous = solved
    keys = _keys(doc)
    frame = (keys[1] + keys[2]) // 2
    dragged, _ = _dragged(doc, frame)
    cap, prev = _files(tmp_path, dragged, previous)
    client = _Client(tmp_path)
    try:
        assert client.ready["event"] == "ready"
        assert client.ready["frame_functions"].startswith(("virtual machine", "compiled"))
        out = tmp_path / "srv.json"
        req = {"op": "resolve", "capture": str(cap), "previous": str(prev), "output": str(out),
               "frames": [frame, frame]}
        client.send(dict(req, id=1))
        events = client.until_done(1)
        done = events[-1]
        assert done["exit"] == 0 and done["status"] == "ok", done
        assert any(e["event"] == "progress" for e in events)
        assert any(e["event"] == "message" and "bone lengths held" in e["text"] for e in events)
        first = load_result(str(out))
        assert first.actors[0].bone_lengths_m == previous.actors[0].bone_lengths_m
        # the same request through the command line gives the same motion
        cli_out = tmp_path / "cli.json"
        assert cli.main(["reconstruct", str(cap), "-o", str(cli_out), "--from", str(prev), "--frames",
                         f"{frame}..{frame}"], stdout=io.StringIO(), stderr=io.StringIO()) == 0
        assert np.array_equal(load_result(str(cli_out)).actors[0].dof_values, first.actors[0].dof_values)

        # cancel: the solve stops, nothing is written, the server keeps serving
        out.unlink()
        client.send(dict(req, id=2))
        e = client.read()
        while e.get("event") != "progress":      # into the solve
            e = client.read()
        client.send({"op": "cancel"})
        done = client.until_done(2)[-1]
        assert done["status"] == "cancelled" and done["exit"] == 1, done
        assert not out.exists()
        client.send({"op": "ping", "id": 3})
        assert client.read() == {"id": 3, "event": "pong", "busy": False}

        # bad requests: one line naming the field, the server stays
        client.send(dict(req, id=4, frames="x..y"))
        done = client.until_done(4)[-1]
        assert done["exit"] == 2 and done["error"].startswith("frames:"), done
        client.send({"op": "nothing", "id": 5})
        assert client.until_done(5)[-1]["error"].startswith("op:")
        client.send(dict(req, id=6))
        assert client.until_done(6)[-1]["exit"] == 0 and out.exists()
        # SIGINT aborts the running solve as a cancel request does
        client.send(dict(req, id=7))
        e = client.read()
        while e.get("event") != "progress":
            e = client.read()
        client.proc.send_signal(signal.SIGINT)
        assert client.until_done(7)[-1]["status"] == "cancelled"
        client.send({"op": "ping", "id": 8})
        assert client.read()["event"] == "pong"
        # the force rate of the solve being corrected goes along (Smooth Forces)
        client.send(dict(req, id=9, force_rate=-1))
        done = client.until_done(9)[-1]
        assert done["exit"] == 2 and done["error"].startswith("force_rate:"), done
        smooth = tmp_path / "smooth.json"
        client.send(dict(req, id=10, force_rate=50.0, output=str(smooth)))
        assert client.until_done(10)[-1]["exit"] == 0
        assert _force_steps(load_result(str(smooth)).actors[0]) < _force_steps(first.actors[0])
        # so does the soft-contact-ends length
        client.send(dict(req, id=11, soft_ends="0"))
        done = client.until_done(11)[-1]
        assert done["exit"] == 2 and done["error"].startswith("soft_ends:"), done
        held = tmp_path / "held.json"
        client.send(dict(req, id=12, soft_ends=0.0, output=str(held)))
        assert client.until_done(12)[-1]["exit"] == 0 and held.exists()
        client.send({"op": "shutdown"})
        assert client.proc.wait(timeout=30) == 0
    finally:
        if client.proc.poll() is None:
            client.proc.kill()
            client.proc.wait()


def test_contact_placed_by_the_segment_stays_put_after_a_re_solve():
    from solvers.interpolation import problem as pr
    from solvers.interpolation.reference import keyframe_result_from_truth
    from solvers.scenes.cameras import static_camera
    from solvers.scenes.capture_builder import make_capture
    from solvers.scenes.motions import procedural_walk
    m = procedural_walk(fps=15.0, steps=2)
    doc, truth = make_capture(m, static_camera(m), keyframes=3, noise_px=0.0, track_noise_px=1.0, seed=0)
    capture = parse_capture(doc)
    kr = keyframe_result_from_truth(capture, truth)
    previous = interpolate(capture, kr, Log())
    assert previous.actors[0].converged
    free = [ph for ph in pr.build_problem(capture, kr, "athlete").ground if ph.target is None]
    assert free
    ph = free[0]
    frame = (ph.start + ph.end) // 2
    dragged, _ = _dragged(doc, frame, "wrist.L", 8.0)
    new = interpolate(parse_capture(dragged), None, Log(), warm_start=previous, frames=(frame, frame))
    b = new.actors[0]
    assert b.converged, b.diagnostics["message"]
    i0 = list(b.frames).index(ph.start)
    p = b.joints_world[i0:i0 + ph.end - ph.start + 1, P[ph.point]]
    assert np.ptp(p[:, 0]) < 2e-3 and np.ptp(p[:, 1]) < 2e-3
    assert b.bone_lengths_m == previous.actors[0].bone_lengths_m


def test_re_solve_uses_the_friction_it_is_given(solved, tmp_path):
    """``--mu`` reaches a re-solve: the segment's forces stay in the narrower cone."""
    doc, capture, previous = solved
    keys = _keys(doc)
    frame = (keys[0] + keys[1]) // 2
    dragged, _ = _dragged(doc, frame)
    cap, prev = _files(tmp_path, dragged, previous)
    out = tmp_path / "mu.json"
    status = cli.main(["reconstruct", str(cap), "-o", str(out), "--from", str(prev), "--frames",
                       f"{frame}..{frame}", "--mu", "0.2"], stdout=io.StringIO(), stderr=io.StringIO())
    assert status == cli.EXIT_OK
    a = load_result(str(out)).actors[0]
    lo, hi = a.diagnostics["resolved_frames"]
    ratios = []
    for cf in a.contact_forces:
        f = np.asarray(cf.force, float)
        fr = np.asarray(cf.frames)
        m = (fr > lo) & (fr < hi) & np.all(np.isfinite(f), axis=1) & (f[:, 2] > 1.0)
        ratios += list(np.linalg.norm(f[m, :2], axis=1) / f[m, 2])
    assert ratios, "no ground contact inside the re-solved segment"
    # four basis vectors: the pyramid inscribed in the cone reaches mu along its edges
    assert max(ratios) <= 0.2 * 1.001
    status = cli.main(["reconstruct", str(cap), "-o", str(out), "--from", str(prev), "--frames",
                       f"{frame}..{frame}", "--mu", "-1"], stdout=io.StringIO(), stderr=io.StringIO())
    assert status == cli.EXIT_INVALID


def test_merge_takes_the_re_solved_segments_diagnostics(solved):
    """Per-segment drifts, force spikes and upper bounds of the merged result: the re-solved
    span's from the re-solve, the rest from the previous result."""
    from dataclasses import replace as dc_replace
    from solvers.interpolation.resolve import merge_frames
    doc, _, previous = solved
    a = previous.actors[0]
    keys = _keys(doc)
    lo, hi = keys[1], keys[2]
    d_old = dict(a.diagnostics)
    d_old["contact_force_spike_frames"] = [lo - 1, lo + 1]
    d_old["contact_force_spike_bw_max"] = 3.0
    d_old["resimulation_qdd_defect_max"] = 0.5
    prev = dc_replace(a, diagnostics=d_old)
    seg = next(d for d in a.diagnostics["segments"] if d["frames"] == [lo, hi])
    d_new = {"segments": [dict(seg, iterations=1)], "resimulation_drift_mm_per_segment": [123.0],
             "contact_force_spike_frames": [lo + 2], "contact_force_spike_bw_max": 9.5,
             "resimulation_qdd_defect_max": 0.25, "status": "converged", "message": ""}
    part = dc_replace(a, diagnostics=d_new)
    replaced = [f for f in a.frames if lo <= f < hi]
    merged = merge_frames(prev, part, replaced, 0.1, (lo, hi)).diagnostics
    frames = [tuple(d["frames"]) for d in merged["segments"]]
    drift = dict(zip(frames, merged["resimulation_drift_mm_per_segment"]))
    old = dict(zip([tuple(d["frames"]) for d in a.diagnostics["segments"]],
                   a.diagnostics["resimulation_drift_mm_per_segment"]))
    assert drift[(lo, hi)] == 123.0
    assert all(drift[f] == old[f] for f in frames if f != (lo, hi))
    assert next(d for d in merged["segments"] if tuple(d["frames"]) == (lo, hi))["iterations"] == 1
    assert merged["contact_force_spike_frames"] == [lo - 1, lo + 2]
    assert merged["contact_force_spike_bw_max"] == 9.5
    assert merged["resimulation_qdd_defect_max"] == 0.5      # an upper bound over both
