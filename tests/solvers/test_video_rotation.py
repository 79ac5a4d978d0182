"""A phone's portrait clip: stored on its side, with a display rotation in its metadata.

Blender from 4.4 shows such a movie turned upright (4.2 and 4.3 show it as stored), and the
annotations are in what Blender shows, so the tracker must read the frames turned the same
way (``solvers.formats.video.video_rotation``, the capture's ``video.rotation_deg``).  The
movies are real (OpenCV's muxer) with the track matrix a phone writes
(``tests/helpers/lens_movie.py``).
"""

import importlib.util
from pathlib import Path

import numpy as np
import pytest

from solvers.formats import DocumentError, parse_capture, validate_video
from solvers.formats.capture_io import capture_to_dict
from solvers.formats.examples import example_capture_doc
from solvers.formats.video import video_rotation
from solvers.tracking.video import read_frames
from solvers.video_metadata import read_display_rotation

_spec = importlib.util.spec_from_file_location(
    "_vm_test_load", Path(__file__).resolve().parents[1] / "helpers" / "load.py")
_load = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_load)
lm = _load.helper("lens_movie")
W, H = 64, 48          # as shown


def upright_frames(n=3):
    """Frames with a white block in the top-left corner and a grey one top-right: no turn or
    mirror of them equals another."""
    out = []
    for i in range(n):
        f = np.zeros((H, W, 3), np.uint8)
        f[:16, :16] = 255
        f[:16, -16:] = 120
        f[-8:, :, 2] = 30 * i
        out.append(f)
    return out


def capture_doc(path, width, height, **video):
    """The spec's example capture on this three-frame clip, its actor keyframed at 1 and 3 and
    not annotated (the video checks do not look at the annotations)."""
    doc = example_capture_doc()
    doc["video"] = {"path": str(path), "width": width, "height": height, "fps": 30.0, "frame_start": 1,
                    "frame_end": 3, **video}
    for a in doc["actors"]:
        a["keyframes"] = [1, 3]
        a["observations"] = []
        a["bone_directions"], a["contacts"] = {}, []
    return doc


@pytest.fixture(scope="module", params=[90, 180, 270])
def phone_clip(request, tmp_path_factory):
    rotation = request.param
    d = tmp_path_factory.mktemp(f"rot{rotation}")
    stored = lm.stored_turned(upright_frames(), rotation)
    path = d / "IMG_0002.MOV"
    path.write_bytes(lm.with_display_rotation(lm.write_movie(d / "stored.mp4", stored), rotation))
    return rotation, path, stored


def test_the_display_rotation_is_read_from_the_track_matrix(phone_clip):
    rotation, path, stored = phone_clip
    h, w = stored[0].shape[:2]
    assert read_display_rotation(path) == (rotation, w, h)
    assert read_display_rotation(path.with_name("stored.mp4")) == (0, w, h)


def test_the_tracker_reads_the_clip_as_blender_shows_it(phone_clip):
    """Shown upright (Blender 4.4 on): a quarter turn is recognised by the capture's size, a
    half turn needs the capture to say so (the add-on does); either way the frames read are
    the upright ones, the white block top-left."""
    rotation, path, stored = phone_clip
    given = {} if rotation != 180 else {"rotation_deg": 180}
    capture = parse_capture(capture_doc(path, W, H, **given))
    assert video_rotation(capture) == rotation
    assert validate_video(capture) == 3
    frames = [img for _, img in read_frames(str(path), 1, 3, W, H, video_rotation(capture))]
    for got, want in zip(frames, upright_frames()):
        assert got.shape == want.shape
        assert np.abs(got.astype(int) - want).mean() < 6          # mp4v's loss only
        assert got[:16, :16].mean() > 200 and 90 < got[:16, -16:].mean() < 150


def test_a_clip_annotated_as_stored_is_read_as_stored(phone_clip):
    """Blender 4.2 and 4.3 show the stored frames: a capture of the stored size (or one that
    says 0) reads them unturned."""
    rotation, path, stored = phone_clip
    h, w = stored[0].shape[:2]
    for given in ({}, {"rotation_deg": 0}):
        capture = parse_capture(capture_doc(path, w, h, **given))
        assert video_rotation(capture) == 0
        validate_video(capture)
        got = next(read_frames(str(path), 1, 1, w, h, 0))[1]
        assert np.abs(got.astype(int) - stored[0]).mean() < 6


def test_a_size_that_fits_neither_way_names_the_turn(phone_clip):
    rotation, path, stored = phone_clip
    capture = parse_capture(capture_doc(path, 2 * W, H, rotation_deg=rotation))
    with pytest.raises(DocumentError, match=rf"video.path.*turned {rotation} degrees.*capture says 128x48"):
        validate_video(capture)


def test_the_field_is_checked_and_written_back(tmp_path):
    with pytest.raises(DocumentError, match=r"video.rotation_deg.*0, 90, 180, 270.*45"):
        parse_capture(capture_doc(tmp_path / "x.mov", W, H, rotation_deg=45))
    capture = parse_capture(capture_doc(tmp_path / "x.mov", W, H, rotation_deg=270))
    assert capture.video.rotation_deg == 270
    assert capture_to_dict(capture)["video"]["rotation_deg"] == 270
    assert "rotation_deg" not in capture_to_dict(parse_capture(capture_doc(tmp_path / "x.mov", W, H)))["video"]


def test_a_variable_frame_rate_is_read_and_warned_of(tmp_path):
    """A phone's held frame (one lasting two): the tracker's check says the rate varies and
    how to convert; a constant-rate movie gets no such warning."""
    from solvers.log import Log
    from solvers.video_metadata import read_frame_durations

    data = lm.write_movie(tmp_path / "cfr.mp4", upright_frames())
    assert read_frame_durations(tmp_path / "cfr.mp4")[:2] == pytest.approx((1 / 30, 1 / 30))
    moov = [b for b in lm.top_boxes(data, 0, len(data)) if b[0] == b"moov"][0]
    assert moov[3] == len(data)
    vfr = tmp_path / "vfr.mp4"
    timescale_delta = 512          # OpenCV's muxer: timescale 15360 at 30 fps
    vfr.write_bytes(lm.with_frame_durations(data, [timescale_delta, 2 * timescale_delta, timescale_delta]))
    shortest, longest, frames = read_frame_durations(vfr)
    assert frames == 3 and longest == pytest.approx(2 * shortest)
    for path, varies in ((tmp_path / "cfr.mp4", False), (vfr, True)):
        log = Log()
        validate_video(parse_capture(capture_doc(path, W, H)), log)
        said = [text for _, text in log.messages if "frame rate varies" in text]
        assert bool(said) == varies
        if varies:
            assert "constant rate" in said[0] and "ffmpeg" in said[0]
