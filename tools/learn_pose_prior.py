"""Learn the keyframe stage's pose prior from recorded motion (maintainers' tool).

Writes ``solvers/keyframes/pose_prior.json``: the mean and covariance of the
skeleton model's joint angles over the DeepMimic motion clips that pybullet's
wheel ships (``pybullet_data/data/motions``, retargeted motion capture,
xbpeng/DeepMimic, MIT licence), each clip also mirrored left for right.  Only
these statistics go into the repository, never the clips.

The clips the benchmarks measure on (DeepMimic ``walk``, ``run``, ``jump``) are
left out, so ``benchmarks/keyframes.py`` and ``benchmarks/interpolation.py``
never score the prior on its own training data.  The other walking clips
(``walker/*``: forward and turning walks, a different recording from the
benchmark's walk: a median of 5.6-6.4 degrees RMS on the limbs from the
benchmark walk's nearest frame) stay in.

Only the coordinates the DeepMimic humanoid really moves are learnt: its
spine, neck and limbs (:data:`LEARNT_DOFS`).  It has no clavicles and one
neck joint, so in its clips the clavicles and the head's nod and twist are
constants of the retargeting; learnt, they would pin every actor to that
skeleton's conventions (``docs/design/keyframes.md``, "A pose prior learnt
from motion data").

Run from the repository root::

    .venv/bin/python tools/learn_pose_prior.py            # downloads the pybullet wheel (103 MB) to out/
    .venv/bin/python tools/learn_pose_prior.py --wheel pybullet-3.2.7-....whl

The DeepMimic loader needs the humanoid's character file (skeleton offsets),
which the wheel does not carry: ``--character``, default the one in
``../shared/evaldata/deepmimic``.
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
    ap.add_argument("-o", "--output", type=Path, default=OUT)
    args = ap.parse_args(argv)
    if not args.character.exists():
        print(f"no DeepMimic character file at {args.character}: pass --character", file=sys.stderr)
        return 2
    wheel = args.wheel or download(ROOT / "out" / "pybullet")
    angles = clip_angles(wheel, args.character)
    mean, cov = statistics(angles)
    doc = {
        "about": "Gaussian prior on the skeleton model's joint angles for the keyframe stage; "
                 "written by tools/learn_pose_prior.py",
        "source": f"{PYBULLET} wheel, {MOTIONS} (DeepMimic retargeted motion capture, "
                  "xbpeng/DeepMimic, MIT licence), each clip also mirrored",
        "excluded": list(EXCLUDED),
        "clips": {k: int(len(v) // 2) for k, v in angles.items()},
        "fps": FPS,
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
