"""Segments whose physically valid motion the images do not show
(solvers.interpolation.image_agreement, and its warning from the pipeline)."""

import copy

import numpy as np
import pytest

from solvers.formats import parse_capture
from solvers.interpolation.image_agreement import DISAGREEMENT_FACTOR, disagreements

from test_interpolation import make_scene, solve  # noqa: E402  (tests/solvers is on sys.path)


def _errors(F=30, P=6, px=1.5, seed=0):
    rng = np.random.default_rng(seed)
    return np.abs(rng.normal(0.0, px, (F, P)))


def test_a_stretch_far_from_the_images_is_found_with_the_frames_in_the_air():
    frames = np.arange(1, 31)
    e = _errors()
    e[14:22] += 25.0                                  # frames 15..22 far off
    touching = np.ones(30, bool)
    touching[12:20] = False                           # frames 13..20 with no contact marked
    out = disagreements(e, frames, [(1, 10), (10, 30)], touching, 2.0)
    assert len(out) == 1
    d = out[0]
    assert d["frames"] == [10, 30] and d["stretch"] == [15, 22]
    assert d["airborne"] == [13, 20]                  # the whole run without a contact
    assert d["reprojection_px_p75"] > DISAGREEMENT_FACTOR * 2.0


def test_one_lost_track_and_unobserved_points_do_not_count():
    frames = np.arange(1, 31)
    e = _errors()
    e[:, :1] += 40.0                                  # one point of six tracked on the wrong limb
    e[5:9] = np.nan                                   # frames 6..9 not observed at all
    assert disagreements(e, frames, [(1, 15), (15, 30)], np.ones(30, bool), 2.0) == []
    # a whole segment far off, with contacts marked throughout: no airborne frames
    e = _errors()
    e[15:] += 12.0
    (d,) = disagreements(e, frames, [(1, 15), (15, 30)], np.ones(30, bool), 2.0)
    assert d["frames"] == [15, 30] and d["airborne"] is None


def test_bad_shapes_and_noise_are_refused_by_name():
    with pytest.raises(ValueError, match="per_point_px, frames, touching"):
        disagreements(np.ones((5, 3)), np.arange(4), [(1, 5)], np.ones(5, bool), 2.0)
    with pytest.raises(ValueError, match="noise_px"):
        disagreements(np.ones((5, 3)), np.arange(5), [(0, 4)], np.ones(5, bool), 0.0)


def _without_contacts(doc, lo, hi):
    """A copy of ``doc`` whose ground contacts leave frames lo..hi unmarked (a missed
    contact: the feet stand on the floor there, the capture says they do not)."""
    doc = copy.deepcopy(doc)
    actor = doc["actors"][0]
    kept = []
    for c in actor["contacts"]:
        for a, b in ((c["start"], min(c["end"], lo - 1)), (max(c["start"], hi + 1), c["end"])):
            if b - a >= 1:
                kept.append(dict(c, start=a, end=b))
    actor["contacts"] = kept
    return doc


def test_a_missed_contact_is_named_with_its_frames_and_a_clean_solve_says_nothing():
    """The generated walk with both feet's contacts cut over frames 8..12: the solve still
    converges (a 0.4 s flight is possible), and the warning names those frames and what to
    mark; the walk as generated has no such warning."""
    doc, capture, truth, kr = make_scene("walk", keyframes=3)
    result, log = solve(capture, kr)
    d = result.actors[0].diagnostics
    assert d["image_disagreement"] == []
    assert not any("disagree" in t for _, t in log.messages)
    cut = parse_capture(_without_contacts(doc, 8, 12))
    result, log = solve(cut, kr)
    a = result.actors[0]
    (far,) = a.diagnostics["image_disagreement"]
    lo, hi = far["airborne"]
    assert lo <= 8 and hi >= 12 and far["reprojection_px_p75"] > DISAGREEMENT_FACTOR * 2.0
    text = next(t for lv, t in log.messages if lv == "WARNING" and "disagree" in t)
    assert f"Frames {lo}..{hi} have no contact marked" in text and "mark those contacts" in text
    assert text in a.diagnostics["warnings"]


def test_marking_the_missed_contact_and_re_solving_its_segment_clears_the_warning():
    """Refinement: the capture with the contacts restored, re-solved over the segment the
    warning named, from the result that has it; the merged result lists no disagreement."""
    from solvers.interpolation.pipeline import interpolate
    from solvers.log import Log
    doc, capture, truth, kr = make_scene("walk", keyframes=3)
    cut = parse_capture(_without_contacts(doc, 8, 12))
    previous, _ = solve(cut, kr)
    (far,) = previous.actors[0].diagnostics["image_disagreement"]
    log = Log()
    new = interpolate(capture, None, log, warm_start=previous, frames=tuple(far["frames"]))
    a = new.actors[0]
    assert a.converged, a.diagnostics["message"]
    assert a.diagnostics["image_disagreement"] == []
    assert not any("misses the images" in t for _, t in log.messages)
    # and the other way round: the re-solve of a cut segment warns, and the list has it
    log = Log()
    again = interpolate(cut, None, log, warm_start=new, frames=tuple(far["frames"]))
    assert [x["frames"] for x in again.actors[0].diagnostics["image_disagreement"]] == [far["frames"]]
    assert any("misses the images" in t for lv, t in log.messages if lv == "WARNING")
