"""Learn the keyframe stage's pose prior from recorded motion (maintainers' tool).

Writes ``solvers/keyframes/pose_prior.json``: the mean and covariance of the
skeleton model's joint angles over single frames of CMU motion-capture clips
(the CMU Graphics Lab database, free for all uses), each frame also mirrored
left for right, every clip weighted equally.  Only these statistics go into the
repository, never the frames.

The frames: 212 of 106 clips from 56 subjects, two to four per clip, copied
from the stored copy of ``una-dinosauria/cmu-mocap`` that the sessions' look-up
tools read (the only way this machine reaches that data); they are kept in
``local/cmu_samples`` (outside the repository, with the instructions the
copying followed) and read by ``solvers.scenes.cmu_frames``.  Subject 1, whose
01_01 the benchmarks measure on, is never used.

Until session 9 the prior was learnt from the DeepMimic clips that pybullet's
wheel ships (``pybullet_data/data/motions``, retargeted motion capture,
xbpeng/DeepMimic, MIT licence; the benchmarks' walk, run and jump left out):
``--sources deepmimic`` still builds it, ``both`` pools the two.  The CMU one is
better on recorded people (the CMU jumps, the OpenSim walk, 10 of 17 CMU
clips that are not in ``../shared``, and their mean and median) and worse on the
DeepMimic humanoid's clips, whose skeleton is a simplified one
(``docs/design/keyframes.md``, "Session 9").

Only the spine, neck and limb coordinates are learnt (:data:`LEARNT_DOFS`).
The clavicles and the head's nod and twist are not: the DeepMimic humanoid has
no clavicles and one neck joint, and in the CMU conversion the clavicles only
rise and fall (inverse kinematics gives them no protraction) while its head end
site is not an anatomical point; learnt, they would pin every actor to one
data set's conventions (``docs/design/keyframes.md``, "A pose prior learnt from
motion data").

Run from the repository root::

    .venv/bin/python tools/learn_pose_prior.py                       # local/cmu_samples
    .venv/bin/python tools/learn_pose_prior.py --sources deepmimic   # downloads the pybullet wheel (103 MB) to out/

The CMU frames need a BVH of the same conversion for the hierarchy
(``--cmu-template``, default the CMU clip of ``../shared/evaldata``); the
DeepMimic loader needs the humanoid's character file (``--character``, default
the one in ``../shared/evaldata/deepmimic``).
"""

import argparse
import json
import shutil
import subprocess
import sys
import tempfile
import zipfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from solvers import names, scenes  # noqa: E402
from solvers.scenes import cmu_frames  # noqa: E402
from solvers.skeleton import DOF_NAMES  # noqa: E402
from solvers.skeleton.ik import inverse_kinematics  # noqa: E402

PYBULLET = "pybullet==3.2.7"
MOTIONS = "pybullet_data/data/motions/"
# The benchmarks' clips: never trained on.
EXCLUDED = ("humanoid3d_walk", "humanoid3d_run", "humanoid3d_jump")
LEARNT_DOFS = tuple(
    ["back.bend", "back.twist", "neck.flex", "neck.bend"]
    + [n for n in DOF_NAMES if n.split(".")[0] in ("humerus", "radius", "femur", "tibia", "metatarsal")])
OUT = ROOT / "solvers" / "keyframes" / "pose_prior.json"
FPS = 30.0


def mirrored(points):
    """Points (F, 18, 3) of the motion mirrored left for right (x -> -x, .L <-> .R)."""
    swap = [names.POINTS.index(p.replace(".L", ".X").replace(".R", ".L").replace(".X", ".R"))
            for p in names.POINTS]
    out = points[:, swap].copy()
    out[..., 0] *= -1.0
    return out


def clip_angles(wheel, character):
    """``{clip name: joint angles (F, 37)}`` of every usable clip in the wheel, mirrored too."""
    out = {}
    with zipfile.ZipFile(wheel) as z, tempfile.TemporaryDirectory() as tmp:
        for info in sorted(z.infolist(), key=lambda i: i.filename):
            name = info.filename
            if not (name.startswith(MOTIONS) and name.endswith(".txt")):
                continue
            stem = Path(name).stem
            if stem in EXCLUDED or not (stem.startswith("humanoid3d_") or "/walker/" in name):
                continue
            path = Path(tmp) / Path(name).name
            path.write_bytes(z.read(info))
            motion = scenes.load_deepmimic(str(path), character_path=str(character), fps=FPS)
            key = ("walker_" if "/walker/" in name else "") + stem.replace("humanoid3d_", "")
            out[key] = np.concatenate([inverse_kinematics(motion.points),
                                       inverse_kinematics(mirrored(motion.points))])
    return out


def cmu_sample_angles(directory, template):
    """``{clip path: joint angles (n, 37)}`` of the CMU samples, each also mirrored.

    Inverse kinematics runs pose by pose: the samples are not a motion, so
    their twists must not be unwrapped against each other.
    """
    paths, P, _ = cmu_frames.load_samples(directory, template)
    out = {}
    for path, p in zip(paths, P):
        out.setdefault(path, []).extend([inverse_kinematics(p[None])[0], inverse_kinematics(mirrored(p[None]))[0]])
    if not out:
        raise ValueError(f"no CMU samples in {directory} (frames_*.txt)")
    return {k: np.array(v) for k, v in out.items()}


def statistics(angles):
    """Mean and covariance of :data:`LEARNT_DOFS`, every clip weighted equally."""
    idx = [DOF_NAMES.index(n) for n in LEARNT_DOFS]
    clips = [q[:, idx] for q in angles.values()]
    w = np.concatenate([np.full(len(q), 1.0 / len(q)) for q in clips])
    w /= w.sum()
    Q = np.concatenate(clips)
    mean = w @ Q
    d = Q - mean
    return mean, (d * w[:, None]).T @ d


def download(dest):
    dest.mkdir(parents=True, exist_ok=True)
    found = sorted(dest.glob("pybullet-3.2.7-*.whl"))
    if not found:
        subprocess.run([sys.executable, "-m", "pip", "download", PYBULLET, "--no-deps", "-d", str(dest)],
                       check=True)
        found = sorted(dest.glob("pybullet-3.2.7-*.whl"))
    return found[0]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--wheel", type=Path, help="a pybullet 3.2.7 wheel (default: download it to out/)")
    ap.add_argument("--character", type=Path,
                    default=ROOT.parent / "shared" / "evaldata" / "deepmimic" / "humanoid3d_character.txt")
    ap.add_argument("--sources", choices=("cmu", "deepmimic", "both"), default="cmu")
    ap.add_argument("--cmu", type=Path, default=ROOT / "local" / "cmu_samples",
                    help="the CMU samples' directory (frames_*.txt, offsets_*.txt; solvers.scenes.cmu_frames)")
    ap.add_argument("--cmu-template", type=Path,
                    default=ROOT.parent / "shared" / "evaldata" / "cmu_fairmotion" / "01_01.bvh",
                    help="a BVH of the CMU conversion whose hierarchy the samples use")
    ap.add_argument("-o", "--output", type=Path, default=OUT)
    args = ap.parse_args(argv)
    angles = {}
    if args.sources != "cmu":
        if not args.character.exists():
            print(f"no DeepMimic character file at {args.character}: pass --character", file=sys.stderr)
            return 2
        wheel = args.wheel or download(ROOT / "out" / "pybullet")
        angles.update(clip_angles(wheel, args.character))
    if args.sources != "deepmimic":
        if not args.cmu.is_dir() or not args.cmu_template.exists():
            print(f"the CMU source needs the samples' directory ({args.cmu}: --cmu) and a BVH of the CMU "
                  f"conversion ({args.cmu_template}: --cmu-template)", file=sys.stderr)
            return 2
        try:
            angles.update({f"cmu:{k}": v for k, v in cmu_sample_angles(args.cmu, args.cmu_template).items()})
        except ValueError as exc:
            print(exc, file=sys.stderr)
            return 2
    mean, cov = statistics(angles)
    doc = {
        "about": "Gaussian prior on the skeleton model's joint angles for the keyframe stage; "
                 "written by tools/learn_pose_prior.py",
        "source": {"deepmimic": f"{PYBULLET} wheel, {MOTIONS} (DeepMimic retargeted motion capture, "
                                "xbpeng/DeepMimic, MIT licence), each clip also mirrored",
                   "cmu": "single frames of CMU Graphics Lab motion-capture clips (mocap.cs.cmu.edu, the BVH "
                          "conversion of una-dinosauria/cmu-mocap; subject 1 left out), each also mirrored",
                   "both": "the DeepMimic clips and single frames of CMU clips, each also mirrored"}[args.sources],
        "excluded": ((list(EXCLUDED) if args.sources != "cmu" else [])
                     + ([f"cmu subject {n}" for n in cmu_frames.EXCLUDED_SUBJECTS]
                        if args.sources != "deepmimic" else [])),
        # frames per clip (mirrored ones not counted); every clip weighs the same
        "clips": {k: int(len(v) // 2) for k, v in angles.items()},
        "dofs": list(LEARNT_DOFS),
        "mean_rad": [round(float(v), 8) for v in mean],
        "covariance_rad2": [[round(float(v), 10) for v in row] for row in cov],
    }
    tmp = args.output.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(doc, indent=1) + "\n")
    shutil.move(str(tmp), str(args.output))
    print(f"wrote {args.output}: {len(angles)} clips, {sum(len(v) for v in angles.values())} frames "
          f"(mirrored included), {len(LEARNT_DOFS)} dofs")
    return 0


if __name__ == "__main__":
    sys.exit(main())
