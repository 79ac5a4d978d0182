"""Command line ``python -m solvers``: exit statuses, stderr lines, the stage registry, the log.

Subprocess tests run the real entry point from the repository root; in-process
tests call ``cli.main`` with a registry of small stage functions (the real
stages are built elsewhere) to exercise the success and failure paths.
"""

import copy
import io
import json
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest

from solvers import cli, stages
from solvers.errors import SolveError
from solvers.formats import Observations, load_capture, load_result
from solvers.formats.examples import example_capture_doc, example_result
from solvers.log import Cancelled, Log
from solvers.names import POINT_INDEX

REPO = Path(__file__).resolve().parents[2]
MACHINE_PREFIXES = ("PROGRESS ", "INFO ", "WARNING ", "ERROR ")


def run(*args):
    return subprocess.run([sys.executable, "-m", "solvers", *map(str, args)], cwd=REPO,
                          capture_output=True, text=True, timeout=300)


def main(*args, registry=None):
    out, err = io.StringIO(), io.StringIO()
    status = cli.main([str(a) for a in args], registry=registry, stdout=out, stderr=err)
    return status, out.getvalue(), err.getvalue()


def write(path, doc):
    path.write_text(json.dumps(doc))
    return path


@pytest.fixture
def capture_file(tmp_path):
    return write(tmp_path / "capture.json", example_capture_doc())


def _write_video(path, frames=12, size=(64, 48)):
    import cv2

    w = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 30, size)
    for i in range(frames):
        w.write(np.full((size[1], size[0], 3), 20 * i, np.uint8))
    w.release()


@pytest.fixture
def video_capture_file(tmp_path):
    _write_video(tmp_path / "v.avi")
    d = example_capture_doc()
    d["video"].update(path="v.avi", width=64, height=48, frame_start=1, frame_end=12)
    d["camera"]["principal_px"] = [32, 24]
    d["actors"][0].update(keyframes=[1, 12], bone_directions={}, contacts=[],
                          observations=[{"point": "knee.L", "frame": 1, "uv": [30, 20], "source": "key"},
                                        {"point": "knee.L", "frame": 12, "uv": [34, 22], "source": "key"}])
    return write(tmp_path / "capture.json", d)


# ---------------------------------------------------------------- subprocess: invalid input -> exit 2

def assert_one_line(text):
    lines = text.splitlines()
    assert len(lines) == 1, text
    assert "Traceback" not in text
    return lines[0]


def test_invalid_document_exits_2_with_one_line_naming_the_field(tmp_path):
    d = example_capture_doc()
    d["actors"][0]["mass_kg"] = -3
    bad = write(tmp_path / "bad.json", d)
    p = run("reconstruct", bad, "-o", tmp_path / "r.json")
    assert p.returncode == 2
    line = assert_one_line(p.stderr)
    assert line == f"error: {bad}: actors[0].mass_kg: expected a positive number, got -3"
    assert not (tmp_path / "r.json").exists()


def test_unreadable_and_broken_files_exit_2(tmp_path):
    broken = tmp_path / "broken.json"
    broken.write_text('{"format": "videomocap.capture/1", ')
    p = run("reconstruct", broken, "-o", tmp_path / "r.json")
    assert p.returncode == 2 and "not valid JSON" in assert_one_line(p.stderr)
    p = run("reconstruct", tmp_path / "absent.json", "-o", tmp_path / "r.json")
    assert p.returncode == 2 and "cannot read the file" in assert_one_line(p.stderr)


def test_track_with_a_video_that_cannot_be_opened_exits_2(tmp_path, capture_file):
    p = run("track", capture_file, "-o", tmp_path / "t.json")  # clip.mp4 does not exist
    assert p.returncode == 2
    assert "video.path: cannot open the video" in assert_one_line(p.stderr)
    (tmp_path / "clip.mp4").write_bytes(b"\x00" * 64)  # exists, but is no video: FFmpeg must stay quiet
    p = run("track", capture_file, "-o", tmp_path / "t.json", "--progress")
    assert p.returncode == 2
    assert assert_one_line(p.stderr).startswith(f"ERROR {capture_file}: video.path: cannot open")


def test_output_must_not_overwrite_the_input(capture_file):
    p = run("reconstruct", capture_file, "-o", capture_file)
    assert p.returncode == 2 and "would overwrite the input" in assert_one_line(p.stderr)
    assert json.loads(capture_file.read_text()) == example_capture_doc()


def test_check_command(tmp_path, capture_file):
    p = run("check", capture_file)
    assert p.returncode == 0 and "valid capture" in p.stdout and "4 keyframes" in p.stdout
    from solvers.formats import save_result
    save_result(tmp_path / "r.json", example_result())
    p = run("check", tmp_path / "r.json")
    assert p.returncode == 0 and "valid result" in p.stdout


# ---------------------------------------------------------------- subprocess: stages not built -> exit 1

def _real_stage_absent(name):
    module = stages.STAGES[name].partition(":")[0]
    try:
        __import__(module)
    except ModuleNotFoundError as e:
        return module == e.name or module.startswith(e.name + ".")
    return False


def test_reconstruct_keyframes_stage(tmp_path, capture_file):
    out = tmp_path / "r.json"
    p = run("reconstruct", capture_file, "-o", out, "--stage", "keyframes")
    if not _real_stage_absent("keyframes"):
        pytest.skip("the keyframes stage is built; its own tests cover it")
    assert p.returncode == 1
    assert "stage 'keyframes' is not built yet" in assert_one_line(p.stderr)
    assert not out.exists()


def test_track_stage(tmp_path, video_capture_file):
    out = tmp_path / "t.json"
    p = run("track", video_capture_file, "-o", out, "--progress")
    if not _real_stage_absent("track"):
        pytest.skip("the track stage is built; its own tests cover it")
    assert p.returncode == 1
    assert assert_one_line(p.stderr) == ("ERROR stage 'track' is not built yet "
                                         "(solvers.tracking.pipeline does not exist)")
    assert not out.exists()


# ---------------------------------------------------------------- registry

def test_registry_names_the_three_stages():
    assert stages.STAGES == {
        "track": "solvers.tracking.pipeline:track_capture",
        "keyframes": "solvers.keyframes.pipeline:solve_keyframes",
        "interpolation": "solvers.interpolation.pipeline:interpolate",
    }


def test_missing_module_or_function_is_not_built(tmp_path, monkeypatch):
    with pytest.raises(stages.StageNotBuilt, match="not built yet"):
        stages.resolve("solvers.no_such_package_xyz.pipeline:run", "demo")
    pkg = tmp_path / "fakestage_pkg"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "half.py").write_text("def other():\n    pass\n")
    (pkg / "broken.py").write_text("import no_such_dependency_xyz\n\ndef run():\n    pass\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    with pytest.raises(stages.StageNotBuilt, match="fakestage_pkg.half has no function run"):
        stages.resolve("fakestage_pkg.half:run")
    with pytest.raises(stages.StageNotBuilt):
        stages.resolve("fakestage_pkg.absent:run")
    # a missing dependency inside an existing stage is a real error, not "not built"
    with pytest.raises(ModuleNotFoundError, match="no_such_dependency_xyz"):
        stages.resolve("fakestage_pkg.broken:run")
    assert stages.resolve("fakestage_pkg.half:other").__name__ == "other"
    assert stages.is_built("x", {"x": "fakestage_pkg.half:other"})
    assert not stages.is_built("x", {"x": "fakestage_pkg.half:run"})


def test_registry_lookup_errors():
    with pytest.raises(KeyError, match="unknown stage"):
        stages.get_stage("dance")
    with pytest.raises(ValueError, match="package.module:function"):
        stages.resolve("solvers.names")
    fn = lambda capture, log: None  # noqa: E731
    assert stages.get_stage("track", {"track": fn}) is fn


def test_cli_reports_a_stage_that_is_not_built(tmp_path, capture_file):
    registry = {"keyframes": "solvers.no_such_package_xyz.pipeline:solve", "interpolation": converged_interpolation}
    status, out, err = main("reconstruct", capture_file, "-o", tmp_path / "r.json", registry=registry)
    assert status == 1 and out == ""
    assert err == "error: stage 'keyframes' is not built yet (solvers.no_such_package_xyz.pipeline does not exist)\n"
    # --stage all checks every stage before running any
    calls = []
    registry = {"keyframes": lambda c, log: calls.append(1), "interpolation": "solvers.no_such_xyz:run"}
    status, _, err = main("reconstruct", capture_file, "-o", tmp_path / "r.json", registry=registry)
    assert status == 1 and "'interpolation' is not built" in err and calls == []
    assert not (tmp_path / "r.json").exists()


# ---------------------------------------------------------------- in-process: stage outcomes

def converged_keyframes(capture, log):
    log.progress(0.5, "keyframe 24")
    log.warning("keyframe 24: only 9 points annotated")
    return example_result(frames=capture.actors[0].keyframes)


def converged_interpolation(capture, keyframe_result, log):
    a = capture.actors[0]
    assert list(keyframe_result.actors[0].frames) == a.keyframes
    log.progress(1.0, "done")
    return example_result(frames=range(a.keyframes[0], a.keyframes[-1] + 1))


def not_converged(capture, log):
    r = example_result(frames=capture.actors[0].keyframes)
    r.actors[0].diagnostics.update(status="max_iterations", message="3000 iterations without convergence")
    return r


def test_keyframes_success_writes_the_result(tmp_path, capture_file):
    out = tmp_path / "r.json"
    status, stdout, err = main("reconstruct", capture_file, "-o", out, "--stage", "keyframes",
                               registry={"keyframes": converged_keyframes})
    assert status == 0, err
    assert err == "warning: keyframe 24: only 9 points annotated\n"
    assert stdout.startswith("reconstructed (keyframes ") and "athlete: 4 frames 1..120" in stdout
    assert stdout.count("\n") == 1
    r = load_result(out)
    assert list(r.actors[0].frames) == [1, 24, 60, 120]
    assert r.actors[0].diagnostics["timings_s"]["keyframes"] == 0.2  # the stage's own figure is kept


def test_all_stages_chain_and_progress_is_machine_readable(tmp_path, capture_file):
    out = tmp_path / "r.json"
    registry = {"keyframes": converged_keyframes, "interpolation": converged_interpolation}
    status, stdout, err = main("reconstruct", capture_file, "-o", out, "--progress", registry=registry)
    assert status == 0, err
    lines = err.splitlines()
    assert all(line.startswith(MACHINE_PREFIXES) for line in lines), err
    assert "PROGRESS 0.100 keyframe 24" in lines  # half of the keyframes' span 0..0.2
    assert "WARNING keyframe 24: only 9 points annotated" in lines
    assert lines[-1] == "PROGRESS 1.000 interpolation: done"
    fractions = [float(line.split()[1]) for line in lines if line.startswith("PROGRESS")]
    assert fractions == sorted(fractions)
    r = load_result(out)
    assert len(r.actors[0].frames) == 120
    assert "interpolation" in r.actors[0].diagnostics["timings_s"]


def test_quiet_prints_nothing_on_success(tmp_path, capture_file):
    status, stdout, err = main("reconstruct", capture_file, "-o", tmp_path / "r.json", "--stage", "keyframes",
                               "--quiet", registry={"keyframes": converged_keyframes})
    assert (status, stdout, err) == (0, "", "")


@pytest.mark.parametrize("stage, fragment", [
    (not_converged, "keyframes did not converge for actor 'athlete' (max_iterations): "
                    "3000 iterations without convergence"),
    (lambda c, log: (_ for _ in ()).throw(SolveError("keyframe 24: fewer than 6 points annotated")),
     "keyframes failed: keyframe 24: fewer than 6 points annotated"),
    (lambda c, log: (_ for _ in ()).throw(Cancelled("stop")), "keyframes: cancelled by the user"),
    (lambda c, log: (_ for _ in ()).throw(ZeroDivisionError("division by zero")),
     "internal error in keyframes: ZeroDivisionError: division by zero (rerun with --traceback for details)"),
    (lambda c, log: "nonsense", "internal error: keyframes returned str, not a Result"),
    (lambda c, log: example_result(name="someone else"), "internal error: keyframes returned actors"),
])
def test_failures_exit_1_and_keep_the_old_output(tmp_path, capture_file, stage, fragment):
    out = tmp_path / "r.json"
    out.write_text("previous result")
    status, stdout, err = main("reconstruct", capture_file, "-o", out, "--stage", "keyframes",
                               registry={"keyframes": stage})
    assert status == 1 and stdout == ""
    last = err.splitlines()[-1]
    assert last.startswith("error: ") and fragment in last, err
    assert out.read_text() == "previous result"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["capture.json", "r.json"]


def test_traceback_flag_shows_the_internal_error(tmp_path, capture_file):
    def buggy(capture, log):
        return 1 / 0

    status, _, err = main("reconstruct", capture_file, "-o", tmp_path / "r.json", "--stage", "keyframes",
                          "--traceback", registry={"keyframes": buggy})
    assert status == 1
    assert "Traceback" in err and "in buggy" in err
    assert err.splitlines()[-1] == "error: internal error in keyframes: ZeroDivisionError: division by zero"


def test_a_nan_result_is_not_written(tmp_path, capture_file):
    def nan_stage(capture, log):
        r = converged_keyframes(capture, log)
        r.actors[0].joints_world[1, 3, 2] = np.nan
        return r

    status, _, err = main("reconstruct", capture_file, "-o", tmp_path / "r.json", "--stage", "keyframes",
                          registry={"keyframes": nan_stage})
    assert status == 1
    assert err.splitlines()[-1] == ("error: internal error: keyframes produced an invalid document: "
                                    "actors[0].joints_world[1][3][2]: expected a finite number, got NaN")
    assert not (tmp_path / "r.json").exists()


def test_a_stage_rejecting_its_input_exits_2(tmp_path, capture_file):
    from solvers.formats import DocumentError

    def picky(capture, log):
        raise DocumentError("actors[0].keyframes[1]", "keyframe 24 has no annotations; annotate it")

    status, _, err = main("reconstruct", capture_file, "-o", tmp_path / "r.json", "--stage", "keyframes",
                          registry={"keyframes": picky})
    assert status == 2
    assert err == f"error: {capture_file}: actors[0].keyframes[1]: keyframe 24 has no annotations; annotate it\n"


# ---------------------------------------------------------------- in-process: track

def fake_track(capture, log):
    out = copy.deepcopy(capture)
    a = out.actors[0]
    frames = np.arange(2, 12)
    new = Observations(frames, np.full(10, POINT_INDEX["knee.L"]), np.c_[30 + 0.4 * (frames - 1), 20 + 0.2 * frames],
                       ["track"] * 10)
    a.observations = Observations.concat(a.observations, new)
    log.progress(0.5, "knee.L")
    return out


def test_track_writes_the_capture_with_track_observations(tmp_path, video_capture_file):
    (tmp_path / "out").mkdir()
    out = tmp_path / "out" / "tracked.json"
    status, stdout, err = main("track", video_capture_file, "-o", out, registry={"track": fake_track})
    assert status == 0, err
    assert "track observations athlete 10" in stdout
    tracked = load_capture(out)
    assert json.loads(out.read_text())["video"]["path"] == "../v.avi"
    assert tracked.video_file() == str(tmp_path / "v.avi")
    a = tracked.actors[0]
    assert len(a.observations) == 12 and (a.observations.source == "track").sum() == 10


def test_track_must_not_edit_annotations(tmp_path, video_capture_file):
    def editing_track(capture, log):
        out = fake_track(capture, log)
        out.actors[0].observations.uv[0] += 1.0
        return out

    out = tmp_path / "t.json"
    status, _, err = main("track", video_capture_file, "-o", out, registry={"track": editing_track})
    assert status == 1 and "changed the user's annotations" in err and not out.exists()


# ---------------------------------------------------------------- log

def test_log_messages_progress_spans_and_cancel():
    seen, event = [], threading.Event()
    log = Log(progress=lambda f, t: seen.append((round(f, 6), t)), cancel=event)
    log.info("focal length\n1450 px")
    log.warning("keyframe 24: few points")
    sub = log.sub(0.5, 1.0).sub(0.0, 0.5)
    sub.progress(0.5, "half")
    sub.error("diverged")
    log.progress(2.0, "clipped")
    assert log.messages == [("INFO", "focal length 1450 px"), ("WARNING", "keyframe 24: few points"),
                            ("ERROR", "diverged")]
    assert seen == [(0.625, "half"), (1.0, "clipped")]
    assert log.count("ERROR") == 1
    assert not sub.cancelled()
    sub.check_cancelled()
    event.set()
    assert log.cancelled() and sub.cancelled()
    with pytest.raises(Cancelled):
        sub.check_cancelled()


def test_log_accepts_a_callable_cancel_and_rejects_others():
    flag = []
    log = Log(cancel=lambda: bool(flag))
    log.progress(0.3, "no callback: ignored")
    assert not log.cancelled()
    flag.append(1)
    assert log.cancelled()
    with pytest.raises(TypeError):
        Log(cancel=True)
    with pytest.raises(ValueError):
        log.sub(0.8, 0.2)


def test_physics_options_reach_the_interpolation_settings(tmp_path, capture_file):
    from solvers.interpolation.problem import ROLL_S
    seen = []

    def interpolation(capture, result, log, settings=None):
        seen.append(settings)
        return converged_interpolation(capture, result, log)

    registry = {"keyframes": converged_keyframes, "interpolation": interpolation}
    out = tmp_path / "r.json"
    status, _, err = main("reconstruct", capture_file, "-o", out, registry=registry)
    assert status == 0, err
    assert seen == [None]                      # no option: the stage's own defaults
    status, _, err = main("reconstruct", capture_file, "-o", out, "--mu", "0.4", "--key-poses", "soft",
                          "--force-rate", "15", registry=registry)
    assert status == 0, err
    s = seen[-1]
    assert (s.mu, s.key_poses, s.force_rate_weight) == (0.4, "soft", 15.0)
    for mode in ("auto", "hard", "refit"):
        status, _, err = main("reconstruct", capture_file, "-o", out, "--key-poses", mode, registry=registry)
        assert status == 0 and seen[-1].key_poses == mode, err
    status, _, err = main("reconstruct", capture_file, "-o", out, "--soft-ends", "0", "--loosen", "0",
                          registry=registry)
    assert status == 0, err
    assert (seen[-1].contact_soft_ends_s, seen[-1].loosen_px_factor) == (0.0, 0.0)
    assert seen[-1].contact_roll_off_s == 0.0      # every marked contact frame held
    status, _, err = main("reconstruct", capture_file, "-o", out, "--soft-ends", "0.05", registry=registry)
    assert status == 0, err
    assert (seen[-1].contact_soft_ends_s, seen[-1].contact_roll_off_s) == (0.05, ROLL_S)
    for mode in ("auto", "position", "velocity"):
        status, _, err = main("reconstruct", capture_file, "-o", out, "--continuity", mode, registry=registry)
        assert status == 0 and seen[-1].continuity == mode, err
    for bad, name in ((("--mu", "0"), "--mu"), (("--force-rate", "-1"), "--force-rate"),
                      (("--soft-ends", "-0.1"), "--soft-ends"), (("--loosen", "-1"), "--loosen"),
                      (("--loosen", "nan"), "--loosen")):
        status, _, err = main("reconstruct", capture_file, "-o", out, *bad, registry=registry)
        assert status == 2 and assert_one_line(err).count(name) == 1, err


# ---------------------------------------------------------------- --shoes, with the real keyframe stage

def test_shoes_lifts_the_soles_of_the_actors_that_say_nothing_of_their_feet(tmp_path, shod_walker):
    """``--shoes`` on a generated walker in 3 cm shoes: the keyframe stage's heel
    comes out more than 2 cm above the bare-foot one, both soles within 1 cm of the truth; an actor
    whose capture gives its own heights keeps them, and the command says so."""
    from solvers import scenes

    m = shod_walker
    cam = scenes.static_camera(m, 1280, 720, azimuth_deg=40.0)
    doc, _ = scenes.make_capture(m, cam, keyframes=6, noise_px=2.0, seed=0, extrinsics="static", known_focal=True)
    capture = write(tmp_path / "capture.json", doc)
    soles = {}
    for shoes in (False, True):
        out = tmp_path / f"r{int(shoes)}.json"
        status, _, err = main("reconstruct", capture, "-o", out, "--stage", "keyframes",
                              *(["--shoes"] if shoes else []))
        assert status == 0, err
        got = load_result(out).actors[0].extra["sole_heights_m"]
        soles[shoes] = np.array([got["ankle"], got["toe"]])
    assert soles[True][0] - soles[False][0] > 0.02
    assert np.abs(soles[True] - [m.sole_heights["ankle"], m.sole_heights["toe"]]).max() < 0.01
    doc["actors"][0]["sole_heights_m"] = {"ankle": 0.09}
    status, _, err = main("reconstruct", write(tmp_path / "own.json", doc), "-o", tmp_path / "r2.json",
                          "--stage", "keyframes", "--shoes")
    assert status == 0 and "--shoes: actor 'walker' gives its own sole heights" in err.replace(
        f"'{doc['actors'][0]['name']}'", "'walker'"), err
    assert load_result(tmp_path / "r2.json").actors[0].extra["sole_heights_m"]["ankle"] == pytest.approx(0.09, abs=0.01)


def test_shoes_is_refused_on_a_re_solve(tmp_path, capture_file):
    status, _, err = main("reconstruct", capture_file, "-o", tmp_path / "r.json", "--from", capture_file,
                          "--frames", "1..5", "--shoes")
    assert status == 2 and "--shoes: not with --from" in assert_one_line(err), err
