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


ONE, MINUS_ONE = 0x00010000, 0xFFFF0000       # 1 and -1 in a track matrix's 16.16 fixed point
# a track matrix turning the stored frames clockwise by 0, 90, 180, 270 degrees, as phones and
# FFmpeg write them ({a b u c d v x y w}, the translation the stored size's)
_MATRICES = {
    0: lambda w, h: (ONE, 0, 0, 0, ONE, 0, 0, 0, 0x40000000),
    90: lambda w, h: (0, ONE, 0, MINUS_ONE, 0, 0, h << 16, 0, 0x40000000),
    180: lambda w, h: (MINUS_ONE, 0, 0, 0, MINUS_ONE, 0, w << 16, h << 16, 0x40000000),
    270: lambda w, h: (0, MINUS_ONE, 0, ONE, 0, 0, 0, w << 16, 0x40000000),
}


def with_display_rotation(data, rotation):
    """``data`` (a movie whose first track is its video) with the track's matrix asking players
    to turn its frames ``rotation`` degrees clockwise, as a phone held upright records."""
    moov = [b for b in top_boxes(data, 0, len(data)) if b[0] == b"moov"][0]
    trak = [b for b in top_boxes(data, moov[2], moov[3]) if b[0] == b"trak"][0]
    tkhd = [b for b in top_boxes(data, trak[2], trak[3]) if b[0] == b"tkhd"][0]
    assert data[tkhd[2]] == 0, "a version 0 track header"
    at = tkhd[2] + 40
    w, h = (v >> 16 for v in struct.unpack(">II", data[at + 36:at + 44]))
    out = bytearray(data)
    out[at:at + 36] = struct.pack(">9I", *_MATRICES[rotation](w, h))
    return bytes(out)


def stored_turned(frames_bgr, rotation):
    """Frames as a phone stores them for a clip shown turned ``rotation`` degrees clockwise:
    turned back the other way."""
    back = {90: cv2.ROTATE_90_COUNTERCLOCKWISE, 180: cv2.ROTATE_180, 270: cv2.ROTATE_90_CLOCKWISE}
    return [cv2.rotate(f, back[rotation]) if rotation else f for f in frames_bgr]


def write_movie(path, frames_bgr, fps=30.0):
    """A real MP4 (OpenCV's muxer, mp4v) of ``frames_bgr``; its bytes."""
    h, w = frames_bgr[0].shape[:2]
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), fps, (w, h))
    assert writer.isOpened(), "OpenCV cannot write mp4v here"
    for f in frames_bgr:
        writer.write(f)
    writer.release()
    return path.read_bytes()


def with_frame_durations(data, deltas):
    """``data`` (a movie whose first track is its video, its movie box last) with the video
    track's frames lasting ``deltas`` (units of the track's timescale): a phone's variable
    frame rate."""
    path = [b"moov", b"trak", b"mdia", b"minf", b"stbl", b"stts"]
    chain, start, end = [], 0, len(data)
    for kind in path:
        box_ = [b for b in top_boxes(data, start, end) if b[0] == kind][0]
        chain.append(box_)
        start, end = box_[2], box_[3]
    assert chain[0][3] == len(data), "the movie box is expected last"
    payload = b"\0\0\0\0" + struct.pack(">I", len(deltas)) + b"".join(struct.pack(">II", 1, d) for d in deltas)
    stts = chain[-1]
    grow = len(payload) - (stts[3] - stts[2])
    out = bytearray(data[:stts[2]] + payload + data[stts[3]:])
    for _kind, head, _a, _b in chain:
        out[head:head + 4] = struct.pack(">I", struct.unpack(">I", data[head:head + 4])[0] + grow)
    return bytes(out)
