"""Accuracy and speed of the 2D multi-joint tracker (issue 4, paper §5.1) on generated videos.

Run from the repository root::

    .venv/bin/python benchmarks/tracking.py              # the full table
    .venv/bin/python benchmarks/tracking.py --quick      # two clips, no occlusion run
    .venv/bin/python benchmarks/tracking.py --timing     # only the 10 joints x 20 frames timing
    .venv/bin/python benchmarks/tracking.py --set init=linear --set lambda_length=0   # ablations
    .venv/bin/python benchmarks/tracking.py --extra --occlusion-seed 100   # held-out clips, occluders
    .venv/bin/python benchmarks/tracking.py --no-timing --no-csrt --every 6   # keyframes 6 frames apart
    .venv/bin/python benchmarks/tracking.py --confidence speed_min_frames=0   # a ConfidenceOptions field

Videos: recorded motion from ``../shared/evaldata`` (skipped when absent) -
three 2 s excerpts of CMU 01_01 (forward jumps, turning; three camera
azimuths) and the DeepMimic run cycle - resampled to 30 fps and rendered by
:func:`solvers.scenes.render_video` (textured, shaded capsule body, brick set,
motion blur, sensor noise) at 640 x 360 from a static camera that frames the
clip.  Keyframes are the capture generator's default (one every 0.5 s; ``--every N``:
one every N frames) with exact annotations; the tracked joints are the ten limb joints (hips, knees,
ankles, elbows, wrists).  Errors are against the noise-free projections of
the recorded joints, self-occluded joints included.

Trackers, side by side on the same frames:

* ``ours``: :func:`solvers.tracking.pipeline.track_capture` (reads the
  video file, reports only points it does not judge lost);
* ``csrt``: OpenCV's CSRT tracker (opencv-contrib), one per joint, started at
  each segment's first keyframe on a box of twice our disc radius, run to the
  next keyframe (a failed update counts as lost);
* ``linear``: linear interpolation of the keyframes.

Figures: mean and 90th-percentile 2D error (px) over the reported positions,
``lost`` = fraction of in-between positions not reported, ``>15px`` = number
of reported positions more than 15 px wrong, the same mean and lost fraction
over the joints the body does not hide (``visible``: the scene generator's
depth test), ``time`` = wall time of the tracker per segment (ours: the whole
stage including video decoding).

The occlusion run draws textured bars (random colour noise) across the body
in runs of 3-6 frames until 30 % of the frames are partly covered (never a
keyframe: the user annotates those), writes the video again and repeats the
comparison.

``--extra`` runs a second set of clips (two other CMU excerpts and azimuths,
the DeepMimic walk and jump) and ``--occlusion-seed N`` other occluders, to
check that settings chosen on the first set carry over.  The timing runs
the stage's work (bin images, gray frames, :func:`track_segment`) on one
thread for OpenBLAS and OpenCV, as the stage does, and reports the best
wall and CPU (``time.process_time``) time of five.

Targets (issue 4): 10 joints x 20 frames in <= 0.2 s; mean error <= 3 px
and at least 2x lower than CSRT; with 30 % of the frames partly occluded no
reported observation more than 15 px wrong.
"""

import argparse
import dataclasses
import json
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import cv2  # noqa: E402

from solvers import names  # noqa: E402
from solvers import scenes  # noqa: E402
from solvers.formats import load_capture, write_json_atomic  # noqa: E402
from solvers.log import Log  # noqa: E402
from solvers.tracking.features import quantize  # noqa: E402
from solvers.tracking.model import build_model, region_sizes  # noqa: E402
from solvers.tracking.occlusion import ConfidenceOptions  # noqa: E402
from solvers.tracking.pipeline import track_capture  # noqa: E402
from solvers.tracking.segment import TrackOptions, one_thread, track_segment  # noqa: E402

EVALDATA = ROOT.parent / "shared" / "evaldata"
WIDTH, HEIGHT, FPS = 640, 360, 30.0
JOINTS = ["hip.L", "knee.L", "ankle.L", "elbow.L", "wrist.L",
          "hip.R", "knee.R", "ankle.R", "elbow.R", "wrist.R"]
# (label, source, first frame at 30 fps, frames, camera azimuth, seed)
CLIPS = [
    ("cmu 01_01 a", "cmu", 200, 61, 30.0, 1),
    ("cmu 01_01 b", "cmu", 420, 61, 80.0, 2),
    ("cmu 01_01 c", "cmu", 600, 61, -40.0, 3),
    ("deepmimic run", "run", 1, 24, 30.0, 4),
]
# a second set (--extra) to check that settings tuned on the first carry over:
# other excerpts, azimuths and motions
EXTRA_CLIPS = [
    ("cmu 01_01 d", "cmu", 60, 61, 150.0, 5),
    ("cmu 01_01 e", "cmu", 310, 61, -100.0, 6),
    ("deepmimic walk", "walk", 1, 38, 60.0, 7),
    ("deepmimic jump", "jump", 1, 53, -20.0, 8),
]


def load_motion(source):
    if source == "cmu":
        return scenes.load_bvh(str(EVALDATA / "cmu_fairmotion" / "01_01.bvh"), fps=FPS)
    return scenes.load_deepmimic(str(EVALDATA / "deepmimic" / f"humanoid3d_{source}.txt"), fps=FPS)


def make_clip(label, source, first, n, azimuth, seed, folder):
    """Render a clip; return (capture path, ground truth, frames)."""
    motion = load_motion(source)
    last = min(first + n - 1, motion.frame_end)
    motion = motion.subclip(first, last)
    camera = scenes.static_camera(motion, WIDTH, HEIGHT, azimuth_deg=azimuth)
    out = Path(folder) / label.replace(" ", "_")
    keyframes = scenes.keyframes_every(motion, KEY_EVERY) if KEY_EVERY else None
    sc = scenes.make_scene(motion, camera, noise_px=0.0, out_dir=out, track_points=JOINTS, seed=seed,
                           keyframes=keyframes)
    return sc.capture_path, sc.ground_truth, read_video(sc.video_path)


def read_video(path):
    cap = cv2.VideoCapture(str(path))
    frames = []
    while True:
        ok, img = cap.read()
        if not ok:
            break
        frames.append(img)
    cap.release()
    return frames


def occlude(frames, truth, keyframes, fraction=0.3, seed=0):
    """Textured bars over the body in runs of frames; returns new frames."""
    rng = np.random.default_rng(seed)
    T = len(frames)
    key_idx = [truth.index(k) for k in keyframes]
    mask = np.zeros(T, bool)
    while mask.mean() < fraction:
        s = int(rng.integers(1, T - 1))
        mask[s:s + int(rng.integers(3, 7))] = True
        mask[key_idx] = False
    out = [f.copy() for f in frames]
    noise = (rng.random((HEIGHT // 4, WIDTH // 4, 3)) * 255).astype(np.uint8)
    noise = cv2.resize(noise, (WIDTH, HEIGHT), interpolation=cv2.INTER_NEAREST)
    t = 0
    while t < T:
        if not mask[t]:
            t += 1
            continue
        e = t
        while e < T and mask[e]:
            e += 1
        body = truth.uv[t][np.isfinite(truth.uv[t]).all(axis=1)]
        centre = body.mean(axis=0) + rng.normal(0, 25, 2)
        angle = rng.uniform(0, np.pi)
        width = rng.uniform(25, 45)
        velocity = rng.normal(0, 2, 2)
        for k in range(t, e):
            c = centre + velocity * (k - t)
            d = np.array([np.cos(angle), np.sin(angle)])
            n = np.array([-d[1], d[0]])
            corners = np.array([c + 400 * d + width / 2 * n, c - 400 * d + width / 2 * n,
                                c - 400 * d - width / 2 * n, c + 400 * d - width / 2 * n])
            m = np.zeros((HEIGHT, WIDTH), np.uint8)
            cv2.fillPoly(m, [corners.astype(np.int32)], 1)
            out[k][m > 0] = noise[m > 0]
        t = e
    return out, mask


def write_video(frames, path):
    w = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), FPS, (WIDTH, HEIGHT))
    w.set(cv2.VIDEOWRITER_PROP_QUALITY, 95)
    for f in frames:
        w.write(f)
    w.release()


def csrt(frames, truth, keyframes, idx, box):
    """CSRT per joint from each segment's first keyframe; (F, J, 2) with NaN where lost."""
    out = np.full((len(frames), len(idx), 2), np.nan)
    for a, b in zip(keyframes[:-1], keyframes[1:]):
        ia, ib = truth.index(a), truth.index(b)
        for j, p in enumerate(idx):
            tr = cv2.TrackerCSRT_create()
            x, y = truth.uv[ia, p]
            s = int(round(box[j]))
            tr.init(frames[ia], (int(round(x - s / 2)), int(round(y - s / 2)), s, s))
            for k in range(ia + 1, ib):
                ok, bb = tr.update(frames[k])
                if ok:
                    out[k, j] = (bb[0] + bb[2] / 2, bb[1] + bb[3] / 2)
    return out


def linear(truth, keyframes, idx):
    out = np.full((len(truth.frames), len(idx), 2), np.nan)
    for a, b in zip(keyframes[:-1], keyframes[1:]):
        ia, ib = truth.index(a), truth.index(b)
        w = np.linspace(0, 1, ib - ia + 1)[:, None, None]
        out[ia:ib + 1] = (1 - w) * truth.uv[ia, idx] + w * truth.uv[ib, idx]
    return out


OPTIONS = TrackOptions()
CONFIDENCE = ConfidenceOptions()
KEY_EVERY = None        # keyframes every N frames (--every); None: the capture generator's default
TRACKERS = ("ours", "csrt", "linear")


def ours(capture_path):
    """Run the stage; (F, J, 2) positions with NaN where not reported, wall time."""
    capture = load_capture(str(capture_path))
    t0 = time.perf_counter()
    out = track_capture(capture, Log(), options=OPTIONS, confidence=CONFIDENCE)
    elapsed = time.perf_counter() - t0
    actor = out.actors[0]
    first = actor.keyframes[0]
    F = actor.keyframes[-1] - first + 1
    uv = np.full((F, len(JOINTS), 2), np.nan)
    col = {names.POINT_INDEX[p]: j for j, p in enumerate(JOINTS)}
    o = actor.observations
    for f, p, xy, s in zip(o.frame, o.point, o.uv, o.source):
        if s == "track" and int(p) in col:
            uv[f - first, col[int(p)]] = xy
    return uv, elapsed


def score(est, truth, keyframes, idx):
    """Errors over reported in-between positions, lost fraction, and both for visible joints."""
    inner = np.ones(len(truth.frames), bool)
    inner[[truth.index(k) for k in keyframes]] = False
    inner[:truth.index(keyframes[0])] = False
    inner[truth.index(keyframes[-1]) + 1:] = False
    e = np.linalg.norm(est[inner] - truth.uv[inner][:, idx], axis=2)
    visible = truth.visible[inner][:, idx]
    reported = np.isfinite(e)
    return e[reported], 1.0 - reported.mean(), e[reported & visible], 1.0 - reported[visible].mean()


def disc_box(truth, keyframes, idx):
    """CSRT box side per joint: twice our disc radius at the first keyframe."""
    model = build_model(JOINTS)      # the disc radius, whatever the options
    uv = truth.uv[truth.index(keyframes[0]), idx]
    _, radius = region_sizes(model, uv, HEIGHT, 1.0, TrackOptions().disc_scale)
    return 2.0 * radius


def row(name, errs, lost, vis_errs, vis_lost, seconds, segs):
    e = np.concatenate(errs)
    ev = np.concatenate(vis_errs)
    over = int((e > 15).sum())
    return (f"  {name:7s} mean {e.mean():6.2f}  p90 {np.percentile(e, 90):6.2f}  max {e.max():6.1f}  "
            f"lost {np.mean(lost):5.3f}  >15px {over:4d}  | visible joints: mean {ev.mean():5.2f} "
            f"lost {np.mean(vis_lost):5.3f} | time/segment {seconds / max(segs, 1):6.3f} s")


def accuracy(folder, clips, occluded, seed_offset=0):
    results = {name: ([], [], [], [], 0.0) for name in TRACKERS}
    idx = [names.POINT_INDEX[p] for p in JOINTS]
    n_segments = 0
    for label, source, first, n, az, seed in clips:
        capture_path, truth, frames = make_clip(label, source, first, n, az, seed, folder)
        doc = json.loads(Path(capture_path).read_text())
        keyframes = doc["actors"][0]["keyframes"]
        if occluded:
            frames, mask = occlude(frames, truth, keyframes, 0.3, seed + seed_offset)
            video = Path(capture_path).parent / "occluded.avi"
            write_video(frames, video)
            doc["video"]["path"] = video.name
            capture_path = Path(capture_path).parent / "occluded.json"
            write_json_atomic(str(capture_path), doc)
            frames = read_video(video)
        segs = len(keyframes) - 1
        n_segments += segs
        per = {}
        est, secs = ours(capture_path)
        per["ours"] = (est, secs)
        if "csrt" in TRACKERS:
            t0 = time.perf_counter()
            est = csrt(frames, truth, keyframes, idx, disc_box(truth, keyframes, idx))
            per["csrt"] = (est, time.perf_counter() - t0)
        t0 = time.perf_counter()
        est = linear(truth, keyframes, idx)
        per["linear"] = (est, time.perf_counter() - t0)
        line = [f"{label:14s} keyframes {keyframes}"]
        for name, (est, secs) in per.items():
            e, lost, ev, lost_v = score(est, truth, keyframes, idx)
            errs, losts, verrs, vlosts, t = results[name]
            errs.append(e)
            losts.append(lost)
            verrs.append(ev)
            vlosts.append(lost_v)
            results[name] = (errs, losts, verrs, vlosts, t + secs)
            line.append(f"{name} {e.mean():.2f}/{np.percentile(e, 90):.1f}/{e.max():.0f} lost {lost:.2f}")
        print("   " + " | ".join(line), flush=True)
    for name, (errs, losts, verrs, vlosts, t) in results.items():
        print(row(name, errs, losts, verrs, vlosts, t, n_segments))
    return results


def timing(folder, repeats=5):
    """10 joints x 20 frames: one segment of the first clip, best of ``repeats``."""
    label, source, first, n, az, seed = CLIPS[0]
    capture_path, truth, frames = make_clip(label + " timing", source, first, 21, az, seed, folder)
    idx = [names.POINT_INDEX[p] for p in JOINTS]
    model = build_model(JOINTS, OPTIONS.joint_discs)
    seg = frames[:21]
    uv = truth.uv[:21, idx]
    walls, cpus = [], []
    for _ in range(repeats):
        w0, c0 = time.perf_counter(), time.process_time()
        with one_thread():       # as the stage runs (solvers.tracking.pipeline)
            Q = quantize(seg, OPTIONS.bins)
            gray = [cv2.cvtColor(f, cv2.COLOR_BGR2GRAY) for f in seg]
            res = track_segment(Q, model, uv[0], uv[-1], options=OPTIONS, gray=gray)
        walls.append(time.perf_counter() - w0)
        cpus.append(time.process_time() - c0)
    e = np.linalg.norm(res.uv[1:-1] - uv[1:-1], axis=2)
    t0 = time.perf_counter()
    read_video(Path(capture_path).parent / "video.mp4")
    decode = time.perf_counter() - t0
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"timing 10 joints x 20 frames (keyframes 20 apart): best wall {min(walls):.3f} s, "
          f"median wall {np.median(walls):.3f} s, best cpu {min(cpus):.3f} s "
          f"(+ video decoding {decode:.3f} s for 21 frames); mean error {e.mean():.2f} px; "
          f"load average {load:.1f} on {os.cpu_count()} cores")


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="two clips, no occlusion run")
    parser.add_argument("--timing", action="store_true", help="only the timing")
    parser.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                        help="override a TrackOptions field (Python literal), e.g. init='linear'")
    parser.add_argument("--extra", action="store_true",
                        help="the second set of clips (other excerpts, azimuths, walk and jump)")
    parser.add_argument("--occlusion-seed", type=int, default=0, metavar="OFFSET",
                        help="add OFFSET to every clip's occluder seed (other occluders)")
    parser.add_argument("--no-timing", action="store_true", help="skip the timing")
    parser.add_argument("--every", type=int, default=None, metavar="N",
                        help="keyframes every N frames (default: the capture generator's, one every 0.5 s)")
    parser.add_argument("--confidence", action="append", default=[], metavar="NAME=VALUE",
                        help="override a ConfidenceOptions field (a number), e.g. speed_scale=0")
    parser.add_argument("--no-csrt", action="store_true", help="leave out OpenCV's CSRT (the slow part)")
    args = parser.parse_args(argv)
    global OPTIONS, CONFIDENCE, KEY_EVERY, TRACKERS
    if args.every is not None and args.every < 2:
        print("--every: keyframes must be at least 2 frames apart")
        return 2
    KEY_EVERY = args.every
    if args.no_csrt:
        TRACKERS = ("ours", "linear")
    conf = {}
    for item in args.confidence:
        name, _, value = item.partition("=")
        if name not in {f.name for f in dataclasses.fields(ConfidenceOptions)}:
            print(f"--confidence: {name!r} is not a ConfidenceOptions field")
            return 2
        try:
            conf[name] = float(value)
        except ValueError:
            print(f"--confidence {name}: expected a number, got {value!r}")
            return 2
    CONFIDENCE = dataclasses.replace(ConfidenceOptions(), **conf)
    if conf:
        print(f"confidence: {conf}")
    import ast
    overrides = {}
    for item in args.set:
        name, _, value = item.partition("=")
        try:
            overrides[name] = ast.literal_eval(value)
        except (ValueError, SyntaxError):
            overrides[name] = value
    OPTIONS = dataclasses.replace(TrackOptions(), **overrides)
    if overrides:
        print(f"options: {overrides}")
    if not (EVALDATA / "cmu_fairmotion" / "01_01.bvh").exists():
        print(f"skipped: {EVALDATA} not found")
        return 0
    with tempfile.TemporaryDirectory(prefix="vm_track_bench_") as folder:
        if not args.no_timing:
            timing(folder)
        if args.timing:
            return 0
        clips = EXTRA_CLIPS if args.extra else CLIPS
        clips = clips[:1] + clips[-1:] if args.quick else clips
        print("clean videos (per clip: mean/p90/max px, lost fraction):")
        accuracy(folder, clips, occluded=False)
        if not args.quick:
            print(f"30 % of frames partly occluded (occluder seeds + {args.occlusion_seed}):")
            accuracy(folder, clips, occluded=True, seed_offset=args.occlusion_seed)
    return 0


if __name__ == "__main__":
    sys.exit(main())
