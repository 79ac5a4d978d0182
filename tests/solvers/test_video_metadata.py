"""The lens a video file states (``solvers.video_metadata``) and the keyframe stage's use of it.

The movies are real (OpenCV's muxer) with the metadata a phone adds put in as Apple's
QuickTime file format places it (``tests/helpers/lens_movie.py``, a box writer that shares
no code with the reader).
"""

import importlib.util
import struct
from pathlib import Path

import cv2
import numpy as np
import pytest

from solvers import scenes
from solvers.formats import parse_capture
from solvers.keyframes.problem import build_problem
from solvers.keyframes.solve import solve_problem
from solvers.video_metadata import (KEY_35MM, KEY_LENS_MODEL, equivalent_from_focal_px,
                                    focal_px_from_equivalent, read_lens_metadata)

_spec = importlib.util.spec_from_file_location(
    "_vm_test_load", Path(__file__).resolve().parents[1] / "helpers" / "load.py")
_load = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_load)
lm = _load.helper("lens_movie")
UTF8, FLOAT32, LENS = lm.UTF8, lm.FLOAT32, lm.LENS
box, apple_meta, top_boxes, opencv_movie, with_track_meta = (lm.box, lm.apple_meta, lm.top_boxes,
                                                             lm.opencv_movie, lm.with_track_meta)


def test_a_movie_without_lens_metadata_says_so(tmp_path):
    path = tmp_path / "plain.mp4"
    opencv_movie(path)
    lens = read_lens_metadata(path)
    assert lens.equivalent_mm is None and lens.source == ""
    assert "does not state a 35 mm-equivalent focal length" in lens.note and "iOS 26" in lens.note


def test_an_iphone_track_states_its_lens(tmp_path):
    """The video track's QuickTime keys: "26.00mm" as UTF-8, and the lens model."""
    path = tmp_path / "IMG_0001.MOV"
    path.write_bytes(with_track_meta(opencv_movie(tmp_path / "a.mp4"), apple_meta(
        [(KEY_LENS_MODEL, UTF8, LENS.encode()), (KEY_35MM, UTF8, b"26.00mm")])))
    assert cv2.VideoCapture(str(path)).read()[0], "the edited movie still plays"
    lens = read_lens_metadata(path)
    assert lens.equivalent_mm == 26.0 and lens.lens_model == LENS
    assert lens.source == "QuickTime metadata"
    assert "26 mm equivalent" in lens.note and LENS in lens.note


def test_movie_level_iso_meta_with_a_number_and_xmp(tmp_path):
    """A full-box ``meta`` in the movie's user data with a float value; a 35 mm focal
    length in an XMP packet when no key states it; out-of-range values are not a lens."""
    data = opencv_movie(tmp_path / "a.mp4")
    moov = [b for b in top_boxes(data, 0, len(data)) if b[0] == b"moov"][0]

    def movie_with(extra):
        body = data[moov[2]:moov[3]] + extra
        return data[:moov[1]] + box(b"moov", body)

    p = tmp_path / "float.mp4"
    p.write_bytes(movie_with(box(b"udta", apple_meta([(KEY_35MM, FLOAT32, struct.pack(">f", 24.0))], iso=True))))
    assert read_lens_metadata(p).equivalent_mm == pytest.approx(24.0)

    xmp = (b'<x:xmpmeta xmlns:x="adobe:ns:meta/"><rdf:RDF><rdf:Description '
           b'exif:FocalLengthIn35mmFilm="28"/></rdf:RDF></x:xmpmeta>')
    p = tmp_path / "xmp.mov"
    p.write_bytes(movie_with(box(b"udta", box(b"XMP_", xmp))))
    lens = read_lens_metadata(p)
    assert lens.equivalent_mm == 28.0 and lens.source == "XMP"

    p = tmp_path / "zero.mov"
    p.write_bytes(movie_with(apple_meta([(KEY_35MM, UTF8, b"0.00mm")])))
    assert read_lens_metadata(p).equivalent_mm is None


def test_the_movie_box_is_found_after_a_64_bit_media_box_and_before_one_to_the_end(tmp_path):
    meta = apple_meta([(KEY_35MM, UTF8, b"13.00mm")])
    moov = box(b"moov", box(b"trak", meta))
    big_mdat = struct.pack(">I4sQ", 1, b"mdat", 16 + 100) + b"\0" * 100
    (tmp_path / "a.mov").write_bytes(box(b"ftyp", b"qt  \0\0\0\0") + big_mdat + moov)
    assert read_lens_metadata(tmp_path / "a.mov").equivalent_mm == 13.0
    to_end = struct.pack(">I4s", 0, b"mdat") + b"\0" * 50
    (tmp_path / "b.mov").write_bytes(box(b"ftyp", b"qt  \0\0\0\0") + moov + to_end)
    assert read_lens_metadata(tmp_path / "b.mov").equivalent_mm == 13.0


def test_files_that_are_not_movies_never_raise(tmp_path):
    (tmp_path / "frame.png").write_bytes(cv2.imencode(".png", np.zeros((8, 8, 3), np.uint8))[1].tobytes())
    assert "not an MP4 or QuickTime movie" in read_lens_metadata(tmp_path / "frame.png").note
    assert "could not read" in read_lens_metadata(tmp_path / "missing.mp4").note
    data = with_track_meta(opencv_movie(tmp_path / "a.mp4"), apple_meta([(KEY_35MM, UTF8, b"26.00mm")]))
    (tmp_path / "cut.mp4").write_bytes(data[:len(data) - 30])     # a copy that stopped early
    assert read_lens_metadata(tmp_path / "cut.mp4").equivalent_mm is None
    (tmp_path / "empty.mp4").write_bytes(b"")
    assert read_lens_metadata(tmp_path / "empty.mp4").equivalent_mm is None


def test_the_equivalent_is_taken_on_the_diagonal():
    assert focal_px_from_equivalent(26.0, 1920, 1080) == pytest.approx(1323.8, abs=0.1)
    assert equivalent_from_focal_px(focal_px_from_equivalent(35.0, 1280, 720), 1280, 720) == pytest.approx(35.0)


def test_an_unknown_focal_length_starts_from_the_video_s_stated_lens(tmp_path):
    """A static camera of unknown focal length and pose, 2 px points: without a stated
    lens the focal length is held at 1.1 x the image width (10 % off here); the video's
    35 mm equivalent puts it within 1 %, and the key poses come nearer the recording."""
    m = scenes.procedural_walk(seed=3)
    cam = scenes.static_camera(m, 1280, 720, azimuth_deg=40.0)
    true_f = float(cam.focal_px[0])
    doc, truth = scenes.make_capture(m, cam, keyframes=8, noise_px=2.0, seed=0, extrinsics="none",
                                     known_focal=False)
    stated = round(equivalent_from_focal_px(true_f * 1.004, 1280, 720), 2)  # "NN.NNmm", as phones round
    movie = tmp_path / "clip.mov"
    movie.write_bytes(with_track_meta(opencv_movie(tmp_path / "a.mp4"), apple_meta(
        [(KEY_35MM, UTF8, f"{stated:.2f}mm".encode()), (KEY_LENS_MODEL, UTF8, LENS.encode())])))
    sols = {}
    for label, path in (("plain", tmp_path / "a.mp4"), ("stated", movie)):
        doc["video"]["path"] = str(path)
        sols[label] = solve_problem(build_problem(parse_capture(doc)))
    plain, stated_sol = sols["plain"], sols["stated"]
    assert abs(plain.focal[0] / true_f - 1) > 0.09
    assert stated_sol.focal[0] == pytest.approx(focal_px_from_equivalent(stated, 1280, 720), rel=1e-9)
    assert abs(stated_sol.focal[0] / true_f - 1) < 0.01
    G = truth.points[[truth.index(f) for f in plain.frames]]

    def err(sol):   # unknown pose: compared after centring each keyframe (the world's gauge)
        d = (sol.points - sol.points.mean(1, keepdims=True)) - (G - G.mean(1, keepdims=True))
        return float(np.linalg.norm(d, axis=-1).mean())

    assert err(stated_sol) < err(plain)
    assert "the video's stated lens" in stated_sol.diagnostics["focal_source"] and LENS in \
        stated_sol.diagnostics["focal_source"]
    assert "a normal lens" in plain.diagnostics["focal_source"]
    warn = [w for w in stated_sol.diagnostics["warnings"] if w.startswith("focal length")]
    assert len(warn) == 1 and "held at the video's stated lens" in warn[0]
