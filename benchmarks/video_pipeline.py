"""From a rendered video to 3D: what the 2D tracker gives the interpolation (issues 4 and 5).

Run from the repository root (the data live in ``../shared/evaldata`` or
``$VIDEOMOCAP_EVALDATA``)::

    .venv/bin/python benchmarks/video_pipeline.py [--motions run,walk] [--every 12 6]
        [--seeds 0] [--floor flat|lowest]

Table 1 (``benchmarks/interpolation.py``) hands the interpolation ``track``
observations of every visible tracked point at every frame, with 2 px of noise:
a perfect tracker.  This benchmark renders the same recordings
(``scenes.make_scene``: textured capsule body, motion blur, sensor noise; 640 x 360,
table 1's static camera, the same 11 tracked points) and runs the stages a user
runs: keyframe annotations with 2 px noise every ``--every`` frames, the 2D tracker
on the video (``solvers.tracking``), then the interpolation with the key poses true
(the interpolation alone) or from the keyframe stage (the whole pipeline).  Rows:

``tracker``     the tracks of the real tracker (it withholds the positions it is not
                sure of: ``lost``);
``perfect``     every visible tracked point at every frame, 2 px noise (table 1's);
``none``        no tracks: the key poses, the contacts and the physics alone.

Figures: 3D joint error (cm, mean over frames and points, no alignment: the camera
is known), the status, and for the tracker the fraction of in-between positions
withheld.  The floor is where the feet stand flat by default (``--floor flat``):
under table 1's floor the run's recorded feet stand 2.5 cm above it, so its true key
poses hold a ball 2.8 cm above where the contact rests it in the next frame, and the
run's rows would measure that instead.

Measured (session 30, ``docs/design/tracking.md``, "Session 30"; seed 0, key poses true /
estimated, cm):

=====  =====  =====  =============  =============  =============
motion every  lost   tracker        perfect        none
=====  =====  =====  =============  =============  =============
run    12     0.72   7.20 / 24.38   3.34 / 17.67   13.59 / 21.24
run    6      0.60   3.79 / 15.93   2.65 / 13.39   4.45 / 17.00
walk   12     0.19   2.00 / 8.62    1.51 / 6.60    2.96 / 7.35
walk   6      0.06   1.30 / 7.07    0.89 / 6.67    1.42 / 7.33
cmu    12     0.15   1.95 / 7.17    1.31 / 5.37    2.50 / 7.65
cmu    6      0.07   1.03 / 9.66    0.78 / 8.28    1.05 / 10.09
=====  =====  =====  =============  =============  =============

On the walk and CMU's jumps the tracker gives most of what perfect tracks give; on the
sprint it withholds most of the fast limbs.  The DeepMimic jump's rows with true key poses
end ``contact_off_floor`` before solving at both spacings: a keyframe falls on a take-off
frame whose ball the labels' toe-tip rule keeps in contact 6.6 cm above the floor, beyond
what the model's toe roll reaches (``--floor lowest`` solves it).
"""

import argparse
import os
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks import interpolation as table1  # noqa: E402
from solvers import names, scenes, stages  # noqa: E402
from solvers.formats import load_capture, parse_capture  # noqa: E402
from solvers.interpolation import problem as pr  # noqa: E402
from solvers.interpolation.pipeline import interpolate  # noqa: E402
from solvers.interpolation.reference import keyframe_result_from_truth  # noqa: E402
from solvers.log import Log  # noqa: E402
from solvers.skeleton import forward_kinematics  # noqa: E402
from solvers.tracking.pipeline import track_capture  # noqa: E402

NOISE_PX = 2.0


def joint_error_cm(result, truth, frame_start):
    a = result.actors[0]
    X = forward_kinematics(a.dof_values, np.array([a.bone_lengths_m[b] for b in names.BONES]))
    f0 = int(a.frames[0]) - frame_start
    return float(np.linalg.norm(X - truth.points[f0:f0 + len(X)], axis=-1).mean() * 100.0), \
        a.diagnostics["status"]


def run(name, every, seed, floor, folder):
    """The tracker's lost fraction and the rows ``(tracks, keys) -> (error cm, status)``."""
    motion = table1.load(name, True, floor=floor)
    camera = table1.static_camera(motion)
    keys = scenes.keyframes_every(motion, every)
    sc = scenes.make_scene(motion, camera, noise_px=NOISE_PX, keyframes=keys,
                           out_dir=os.path.join(folder, f"{name}_{every}_{seed}"),
                           track_points=list(table1.TRACKED), seed=seed)
    truth = sc.ground_truth
    bare = load_capture(sc.capture_path)
    tracked = track_capture(bare, Log())
    obs = tracked.actors[0].observations
    reported = int(sum(1 for s in obs.source if s == "track"))
    possible = (keys[-1] - keys[0] + 1 - len(keys)) * len(table1.TRACKED)
    doc, _ = scenes.make_capture(motion, camera, keyframes=keys, noise_px=NOISE_PX,
                                 track_points=list(table1.TRACKED), seed=seed, track_noise_px=NOISE_PX)
    perfect = parse_capture(doc)
    rows = {}
    for tracks, capture in (("tracker", tracked), ("perfect", perfect), ("none", bare)):
        for kind in ("true", "estimated"):
            if kind == "true":
                kr = keyframe_result_from_truth(capture, truth)
            else:
                kr = stages.get_stage("keyframes")(capture, Log())
            res = interpolate(capture, kr, Log(), pr.Settings())
            rows[tracks, kind] = joint_error_cm(res, truth, motion.frame_start)
    return 1.0 - reported / max(possible, 1), rows


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--motions", default="run,walk", help="of table 1's: cmu, jump, run, walk")
    ap.add_argument("--every", type=int, nargs="+", default=[12, 6], metavar="N",
                    help="keyframes every N frames (default: 12 and 6)")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0], metavar="S")
    ap.add_argument("--floor", choices=("flat", "lowest"), default="flat",
                    help="the recordings' floor (default flat: see the module docstring)")
    args = ap.parse_args(argv)
    if any(e < 2 for e in args.every):
        print("error: --every: keyframes must be at least 2 frames apart", file=sys.stderr)
        return 2
    if not table1.evaldata().is_dir():
        print(f"evaldata not found at {table1.evaldata()}; set VIDEOMOCAP_EVALDATA")
        return 2
    head = (f"{'motion':<6} {'every':>5} {'seed':>4} {'lost':>5} | "
            + " | ".join(f"{t + ' ' + k:>18}" for t in ("tracker", "perfect", "none")
                         for k in ("true", "est.")))
    print("3D joint error cm (status when not converged); key poses true or estimated")
    print(head)
    print("-" * len(head))
    with tempfile.TemporaryDirectory(prefix="vm_video_bench_") as folder:
        for name in args.motions.split(","):
            for every in args.every:
                for seed in args.seeds:
                    lost, rows = run(name, every, seed, args.floor, folder)
                    cells = []
                    for t in ("tracker", "perfect", "none"):
                        for k in ("true", "estimated"):
                            e, status = rows[t, k]
                            cells.append(f"{e:6.2f}" + ("" if status == "converged" else f" {status[:11]}"))
                    print(f"{name:<6} {every:>5} {seed:>4} {lost:5.2f} | "
                          + " | ".join(f"{c:>18}" for c in cells), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
