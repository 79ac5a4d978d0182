"""CMU frames kept as text rows (``solvers.scenes.cmu_frames``): built here from the CMU clip
of ``../shared/evaldata`` written in the rows' format, so they can be checked against the
clip read whole (skipped without it)."""

from pathlib import Path

import numpy as np
import pytest

from solvers import names
from solvers.scenes import cmu_frames
from solvers.scenes.evaldata import bvh_points, parse_bvh_text

CMU_CLIP = Path(__file__).resolve().parents[3] / "shared" / "evaldata" / "cmu_fairmotion" / "01_01.bvh"
pytestmark = pytest.mark.skipif(not CMU_CLIP.exists(), reason="needs ../shared/evaldata")


def _clip():
    text = CMU_CLIP.read_text()
    joints, _, data = parse_bvh_text(text, str(CMU_CLIP))
    head = text.partition("MOTION")[0]
    offsets = " ".join(" ".join(ln.split()[1:4]) for ln in head.splitlines() if ln.strip().startswith("OFFSET"))
    return joints, data, offsets


def _values(row):
    return " ".join(repr(v) for v in row)


def test_samples_are_the_clips_points(tmp_path):
    joints, data, offsets = _clip()
    frames = [500, 1500, 2500]
    rows = [f"002/02_01.bvh\t{k}\t{_values(data[f])}" for k, f in enumerate(frames)]
    uncaptured = data[700].copy()
    uncaptured[57:63] = 0.0                                                  # the left arm
    rows.append(f"002/02_01.bvh\t9\t{_values(uncaptured)}")
    rows.append(f"001/01_01.bvh\t0\t{_values(data[800])}")                   # the benchmark's subject
    (tmp_path / "frames_a.txt").write_text("\n".join(rows) + "\n")
    (tmp_path / "offsets_a.txt").write_text(f"002/02_01.bvh\t{offsets}\n")
    paths, P, dropped = cmu_frames.load_samples(tmp_path, CMU_CLIP)
    assert paths == ["002/02_01.bvh"] * 3 and dropped == ["002/02_01.bvh"]
    assert np.abs(P - bvh_points(joints, data[frames])[0]).max() < 1e-12


def test_bad_sample_rows_are_named(tmp_path):
    _, data, offsets = _clip()
    (tmp_path / "offsets_a.txt").write_text(f"002/02_01.bvh\t{offsets}\n")
    (tmp_path / "frames_b.txt").write_text("003/03_01.bvh\t0\t1 2 3\n")
    with pytest.raises(ValueError, match=r"frames_b.txt:1: .*group\(s\) of 96 values, got \[3\]"):
        cmu_frames.load_samples(tmp_path, CMU_CLIP)
    (tmp_path / "frames_b.txt").write_text(f"003/03_01.bvh\t0\t{_values(data[900])}\n")
    with pytest.raises(ValueError, match=r"no offsets row for subject 3"):
        cmu_frames.load_samples(tmp_path, CMU_CLIP)
    with pytest.raises(ValueError, match="not a BVH of the CMU conversion"):
        cmu_frames.load_samples(tmp_path, tmp_path / "frames_b.txt")


def test_moments_make_a_motion_of_single_moment_contacts(tmp_path):
    joints, data, offsets = _clip()
    n = len(data)
    at = [int(n * (0.15 + 0.1 * k)) for k in range(8)]
    rows = [f"002/02_01.bvh\t{i}\t{_values(data[i])}\t{_values(data[i + 1])}" for i in at]
    (tmp_path / "clips_a.txt").write_text("\n".join(rows[::-1]) + "\n")      # any order
    (tmp_path / "offsets_a.txt").write_text(f"002/02_01.bvh\t{offsets}\n")
    (m,), skipped = cmu_frames.load_moments(tmp_path, CMU_CLIP)
    assert skipped == []
    assert m.n_frames == 15 and m.name == "02_01"
    P = bvh_points(joints, data[at])[0].reshape(-1, 3)
    Q = m.points[0::2].reshape(-1, 3)
    # the clip moved rigidly onto its floor, which tilts at most 3 degrees
    assert np.abs(np.linalg.norm(Q[:, None] - Q[None], axis=-1)
                  - np.linalg.norm(P[:, None] - P[None], axis=-1)).max() < 1e-9
    assert 0.0 <= m.meta["floor_tilt_deg"] <= 3.0
    assert np.allclose(m.points[1::2], 0.5 * (m.points[0:-1:2] + m.points[2::2]))
    for p in names.FOOT_CONTACT_POINTS:
        c = m.ground_contacts[p]
        assert not c[1::2].any()                                              # never across moments
    assert sum(m.ground_contacts[p].sum() for p in names.FOOT_CONTACT_POINTS) >= 8
    for p in names.FOOT_CONTACT_POINTS:                                       # contacts on the floor
        sole = m.sole_heights["ankle" if p.startswith("ankle") else "toe"]
        z = m.point(p)[m.ground_contacts[p], 2] - sole
        assert np.all(np.abs(z) < cmu_frames.CONTACT_HEIGHT_M)
    bad = data[at[3]].copy()
    bad[9:18] = 0.0                                                           # the left leg
    rows[3] = f"002/02_01.bvh\t{at[3]}\t{_values(bad)}\t{_values(data[at[3] + 1])}"
    (tmp_path / "clips_a.txt").write_text("\n".join(rows) + "\n")
    assert cmu_frames.load_moments(tmp_path, CMU_CLIP) == ([], ["002/02_01.bvh"])
    (tmp_path / "clips_a.txt").write_text("\n".join(rows[:3] + rows[4:]) + "\n")
    with pytest.raises(ValueError, match="needs 8 moments"):
        cmu_frames.load_moments(tmp_path, CMU_CLIP)


def test_a_tilted_floor_is_levelled():
    """A clip recorded on a floor that slopes 1 degree along the walk comes out level."""
    joints, data, _ = _clip()
    n = len(data)
    at = np.array([int(n * (0.15 + 0.1 * k)) for k in range(8)])
    Pa, Pb = bvh_points(joints, data[at])[0], bvh_points(joints, data[at + 1])[0]
    travel = Pa[-1, names.POINT_INDEX["pelvis"], :2] - Pa[0, names.POINT_INDEX["pelvis"], :2]
    axis = np.array([-travel[1], travel[0], 0.0]) / np.linalg.norm(travel)
    t = np.radians(1.0)
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    R = np.eye(3) + np.sin(t) * K + (1 - np.cos(t)) * K @ K
    level = cmu_frames._moment_motion("002/02_01.bvh", Pa, Pb)
    tilted = cmu_frames._moment_motion("002/02_01.bvh", Pa @ R.T, Pb @ R.T)
    assert abs(tilted.meta["floor_tilt_deg"] - 1.0) < abs(level.meta["floor_tilt_deg"]) + 0.2
    toes = [names.POINT_INDEX[p] for p in ("toe.L", "toe.R")]
    assert np.abs(tilted.points[0::2][:, toes, 2] - level.points[0::2][:, toes, 2]).max() < 0.01


def test_a_platform_is_not_the_floor():
    """Moments spent on a platform 40 cm up leave the floor where the other moments stand."""
    joints, data, _ = _clip()
    n = len(data)
    at = np.array([int(n * (0.15 + 0.1 * k)) for k in range(8)])
    Pa, Pb = bvh_points(joints, data[at])[0], bvh_points(joints, data[at + 1])[0]
    level = cmu_frames._moment_motion("002/02_01.bvh", Pa, Pb)
    up = np.zeros(8)
    up[2:6] = 0.4
    raised = cmu_frames._moment_motion("002/02_01.bvh", Pa + up[:, None, None] * [0, 0, 1],
                                       Pb + up[:, None, None] * [0, 0, 1])
    low = [0, 1, 6, 7]
    assert np.abs(raised.points[0::2][low] - level.points[0::2][low]).max() < 0.01
    for p in names.FOOT_CONTACT_POINTS:                                       # no contact up there
        assert not raised.ground_contacts[p][0::2][2:6].any()
