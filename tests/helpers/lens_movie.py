"""Real movies with the lens metadata a phone writes, for the tests.

OpenCV's FFmpeg muxer writes the movie; the metadata is put in as Apple's
QuickTime file format places it (a ``meta`` box of ``hdlr`` ``mdta``, ``keys`` and
``ilst``, in the video track as AVFoundation stores camera keys) by this file's own
box writer, which shares no code with ``solvers.video_metadata``'s reader.
"""

import struct

import cv2
import numpy as np

UTF8, FLOAT32 = 1, 23
LENS = "iPhone 16 Pro back camera 6.765mm f/1.78"
KEY_35MM = "com.apple.quicktime.camera.focal_length.35mm_equivalent"
KEY_LENS_MODEL = "com.apple.quicktime.camera.lens_model"


def box(kind, payload):
    return struct.pack(">I4s", 8 + len(payload), kind) + payload


def full_box(kind, payload):
    return box(kind, b"\0\0\0\0" + payload)


def apple_meta(items, iso=False):
    """A ``meta`` box of ``items`` ``[(key, type code, value bytes)]``; ``iso``: the MP4
    full-box form (version and flags before the children) instead of QuickTime's."""
    hdlr = full_box(b"hdlr", b"\0\0\0\0mdta" + b"\0" * 12 + b"\0")
    keys = full_box(b"keys", struct.pack(">I", len(items))
                    + b"".join(struct.pack(">I4s", 8 + len(k.encode()), b"mdta") + k.encode() for k, _, _ in items))
    ilst = box(b"ilst", b"".join(
        box(struct.pack(">I", i + 1), box(b"data", struct.pack(">I", code) + b"\0\0\0\0" + value))
        for i, (_, code, value) in enumerate(items)))
    children = hdlr + keys + ilst
    return full_box(b"meta", children) if iso else box(b"meta", children)


def top_boxes(data, start, end):
    """``(type, header start, payload start, end)`` of 32-bit-size boxes (the test's own walk)."""
    out, pos = [], start
    while pos + 8 <= end:
        size, kind = struct.unpack(">I4s", data[pos:pos + 8])
        out.append((kind, pos, pos + 8, pos + size))
        pos += size
    return out


def opencv_movie(path, frames=4):
    """A real MP4 from OpenCV's muxer (its movie box after the media data)."""
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), 30.0, (64, 48))
    assert writer.isOpened(), "OpenCV cannot write mp4v here"
    for i in range(frames):
        writer.write(np.full((48, 64, 3), 40 * i, np.uint8))
    writer.release()
    return path.read_bytes()


def with_track_meta(data, meta):
    """``data`` with ``meta`` appended to its first track, as AVFoundation stores camera keys."""
    moov = [b for b in top_boxes(data, 0, len(data)) if b[0] == b"moov"][0]
    trak = [b for b in top_boxes(data, moov[2], moov[3]) if b[0] == b"trak"][0]
    assert moov[3] == len(data), "the movie box is expected last (no chunk offsets to move)"
    out = bytearray(data[:trak[3]] + meta + data[trak[3]:])
    for head in (moov[1], trak[1]):
        out[head:head + 4] = struct.pack(">I", struct.unpack(">I", data[head:head + 4])[0] + len(meta))
    return bytes(out)


def phone_movie(path, equivalent_mm, lens_model=LENS, frames=4):
    """A real movie at ``path`` whose video track states ``equivalent_mm`` ("26.00mm")."""
    plain = path.with_name(path.stem + "_plain.mp4")
    data = opencv_movie(plain, frames)
    items = [(KEY_35MM, UTF8, f"{equivalent_mm:.2f}mm".encode())]
    if lens_model:
        items.insert(0, (KEY_LENS_MODEL, UTF8, lens_model.encode()))
    path.write_bytes(with_track_meta(data, apple_meta(items)))
    return path
