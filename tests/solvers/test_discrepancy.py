"""Over-smoothed segments are solved again with less smoothing (``discrepancy.py``).

The generated jump at 15 fps: its flight segment reprojects 5.8 px from 1 px tracks at the
default acceleration weight (the weight is per frame^2, so it smooths harder at a low frame
rate); loosened, it comes back to the images and nearer the motion that made them.
"""

import numpy as np
import pytest

from solvers.interpolation import problem as pr
from solvers.interpolation.discrepancy import LOOSEN_DIVISOR, segment_accel_weights, weight_within
from solvers.interpolation.pipeline import interpolate
from solvers.log import Log
from solvers.skeleton import forward_kinematics

from test_interpolation import make_scene, with_keyframe  # noqa: E402  (tests/solvers is on sys.path)


@pytest.fixture(scope="module")
def jump15():
    doc, capture, truth, kr = make_scene("jump", fps=15.0)
    out = {}
    for factor in (0.0, pr.Settings().loosen_px_factor):
        log = Log()
        out[factor] = (interpolate(capture, kr, log, pr.Settings(loosen_px_factor=factor)), log)
    return doc, capture, truth, kr, out


def _error_cm(actor, truth):
    X = forward_kinematics(actor.dof_values, truth.lengths)
    return 100.0 * float(np.linalg.norm(X - truth.points[actor.frames - 1], axis=-1).mean())


def test_an_over_smoothed_segment_is_loosened(jump15):
    _, _, truth, _, out = jump15
    off, (on, log) = out[0.0][0].actors[0], out[pr.Settings().loosen_px_factor]
    on = on.actors[0]
    assert on.diagnostics["status"] == off.diagnostics["status"] == "converged"
    limit = pr.Settings().loosen_px_factor * pr.Settings().noise_px
    seg_off = {tuple(d["frames"]): d for d in off.diagnostics["segments"]}
    seg_on = {tuple(d["frames"]): d for d in on.diagnostics["segments"]}
    loosened = [f for f, d in seg_on.items() if "accel_weight" in d]
    assert loosened, seg_on
    for f in loosened:
        assert seg_off[f]["reprojection_px_mean"] > limit
        assert seg_on[f]["reprojection_px_mean"] < 0.9 * seg_off[f]["reprojection_px_mean"]
        assert seg_on[f]["accel_weight"] == pr.ACCEL_WEIGHT / LOOSEN_DIVISOR     # a jump flies
        assert any(f"frames {f[0]}..{f[1]}" in t and "acceleration weight" in t for _, t in log.messages)
        tried = seg_on[f]["loosened"]
        assert tried["kept"] and tried["tried"]["status"] == "converged"
        assert tried["reprojection_px_before"] > limit
    # the other segments are untouched, and nothing is loosened with the factor 0
    for f, d in seg_on.items():
        if f not in loosened:
            assert d["reprojection_px_mean"] == seg_off[f]["reprojection_px_mean"]
    assert not any("accel_weight" in d for d in seg_off.values())
    assert _error_cm(on, truth) < _error_cm(off, truth) - 0.3


def test_a_re_solve_keeps_the_loosened_weight(jump15):
    doc, _, _, _, out = jump15
    from solvers.formats import parse_capture
    previous = out[pr.Settings().loosen_px_factor][0]
    seg = next(d for d in previous.actors[0].diagnostics["segments"] if "accel_weight" in d)
    mid = (seg["frames"][0] + seg["frames"][1]) // 2
    capture = parse_capture(doc)
    again = interpolate(capture, None, Log(), pr.Settings(), warm_start=previous, frames=(mid, mid))
    segs = {tuple(d["frames"]): d for d in again.actors[0].diagnostics["segments"]}
    assert segs[tuple(seg["frames"])]["accel_weight"] == seg["accel_weight"]
    assert again.actors[0].diagnostics["status"] == "converged"


def test_a_new_keyframe_inside_a_loosened_segment_keeps_its_weight_on_both_sides(jump15):
    doc, _, _, _, out = jump15
    from solvers.formats import parse_capture
    previous = out[pr.Settings().loosen_px_factor][0]
    seg = next(d for d in previous.actors[0].diagnostics["segments"] if "accel_weight" in d)
    a, b = seg["frames"]
    frame = (a + b) // 2
    again = interpolate(parse_capture(with_keyframe(doc, frame)), None, Log(), pr.Settings(),
                        warm_start=previous, frames=(frame, frame))
    assert again.actors[0].diagnostics["status"] == "converged"
    segs = {tuple(d["frames"]): d for d in again.actors[0].diagnostics["segments"]}
    assert segs[(a, frame)]["accel_weight"] == segs[(frame, b)]["accel_weight"] == seg["accel_weight"]


def test_loosen_setting_is_validated():
    with pytest.raises(ValueError, match="settings.loosen_px_factor"):
        pr.Settings(loosen_px_factor=-1.0).validate()
    pr.Settings(loosen_px_factor=0.0).validate()


def test_segment_accel_weights_reads_only_loosened_segments():
    segs = [{"frames": [1, 13]}, {"frames": [13, 25], "accel_weight": 600.0},
            {"frames": [25, 37], "accel_weight": 3000.0}, {"accel_weight": 100.0},
            {"frames": [37, 40], "accel_weight": float("nan")}, {"frames": [40, 44], "accel_weight": "600"},
            {"frames": [44, 48], "accel_weight": -1.0}, "not a segment"]
    assert segment_accel_weights(segs, 3000.0) == {(13, 25): 600.0}
    assert segment_accel_weights(None, 3000.0) == {}


def test_a_segment_split_by_a_new_keyframe_keeps_the_weight_of_the_one_it_was_part_of():
    weights = {(13, 25): 600.0, (25, 37): 120.0}
    assert weight_within(weights, (13, 25)) == 600.0
    assert weight_within(weights, (13, 19)) == weight_within(weights, (19, 25)) == 600.0
    assert weight_within(weights, (31, 37)) == 120.0
    assert weight_within(weights, (19, 31)) is None          # across two: the settings' own
    assert weight_within(weights, (1, 13)) is None
