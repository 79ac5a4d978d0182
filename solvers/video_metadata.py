"""What a video file says about its lens: the 35 mm-equivalent focal length.

Phones know their lens and some write it into the video:

* Apple's QuickTime metadata (an ``mdta`` ``keys`` / ``ilst`` pair in a ``meta``
  box; AVFoundation writes camera keys as the video track's metadata):
  ``com.apple.quicktime.camera.focal_length.35mm_equivalent`` (iOS 26 and
  later; UTF-8 such as ``"26.00mm"``) and ``com.apple.quicktime.camera.lens_model``
  (``"iPhone 16 Pro back camera 6.765mm f/1.78"``), beside the older
  ``com.apple.quicktime.make`` / ``model``;
* XMP packets (``udta/XMP_`` in QuickTime files, the XMP ``uuid`` box in MP4),
  whose ``exif:FocalLengthIn35mmFilm`` some cameras and editors fill.

:func:`read_lens_metadata` reads only the file's ``moov`` box (it seeks past
the media data, so a long clip costs no more than a short one) and never
raises for a file that is not an MP4 or QuickTime movie, or one without such
metadata: it returns a :class:`LensMetadata` whose ``note`` says what was
found.  Pure standard library: both the add-on and the solvers read it.
"""

import math
import os
import re
import struct
from dataclasses import dataclass

__all__ = ["LensMetadata", "read_lens_metadata", "read_display_rotation", "read_frame_durations",
           "focal_px_from_equivalent",
           "equivalent_from_focal_px", "FULL_FRAME_DIAGONAL_MM", "KEY_35MM", "KEY_LENS_MODEL"]

KEY_35MM = "com.apple.quicktime.camera.focal_length.35mm_equivalent"
KEY_LENS_MODEL = "com.apple.quicktime.camera.lens_model"
KEY_MAKE = "com.apple.quicktime.make"
KEY_MODEL = "com.apple.quicktime.model"
FULL_FRAME_DIAGONAL_MM = math.hypot(36.0, 24.0)
# the XMP packet's uuid box in an MP4 (Adobe's XMP specification, part 3)
XMP_UUID = bytes.fromhex("BE7ACFCB97A942E89C71999491E3AFAC")
# boxes whose children are boxes, on the way to metadata
_CONTAINERS = {b"moov", b"trak", b"udta", b"mdia", b"minf"}
# a movie box larger than this is not read (a damaged size field, not metadata)
MAX_MOOV_BYTES = 256 * 1024 * 1024
# 35 mm equivalents a camera states: wider or longer is a misread field
EQUIVALENT_RANGE_MM = (5.0, 2000.0)
_NUMBER = re.compile(r"[-+]?\d+(?:[.,]\d+)?")
_XMP_35MM = re.compile(r"FocalLengthIn35mm(?:Film|Format)\s*(?:=\s*[\"']\s*([\d.]+)|>\s*([\d.]+)\s*<)")


@dataclass(frozen=True)
class LensMetadata:
    """The lens a video file states.

    Attributes
    ----------
    equivalent_mm : float or None
        The 35 mm-equivalent focal length (mm, on the frame's diagonal), None when
        the file does not state it.
    lens_model, make, model : str or None
        The camera's description of its lens and itself, when written.
    source : str
        Where ``equivalent_mm`` came from (``"QuickTime metadata"``, ``"XMP"``) or "".
    note : str
        One sentence for the user: what was found, or why nothing was.
    """

    equivalent_mm: object = None
    lens_model: object = None
    make: object = None
    model: object = None
    source: str = ""
    note: str = ""

    def describe(self):
        """The camera in a few words (``"Apple iPhone 16 Pro, iPhone 16 Pro back camera ..."``), or ""."""
        who = " ".join(x for x in (self.make, self.model) if x)
        return ", ".join(x for x in (who, self.lens_model) if x)


def focal_px_from_equivalent(equivalent_mm, width, height):
    """Focal length (px) of a ``width`` x ``height`` image whose lens is stated as a 35 mm
    equivalent: the same diagonal angle of view as that lens on a 36 x 24 mm frame, the
    definition the equivalent uses (CIPA DC-004), not the width's."""
    return float(equivalent_mm) * math.hypot(width, height) / FULL_FRAME_DIAGONAL_MM


def equivalent_from_focal_px(focal_px, width, height):
    """The 35 mm equivalent (mm) of a focal length of ``focal_px`` on ``width`` x ``height``."""
    return float(focal_px) / math.hypot(width, height) * FULL_FRAME_DIAGONAL_MM


def _boxes(data, start=0, end=None):
    """``(type, payload start, payload end)`` of the boxes in ``data[start:end]``."""
    end = len(data) if end is None else end
    pos = start
    while pos + 8 <= end:
        size, kind = struct.unpack(">I4s", data[pos:pos + 8])
        head = 8
        if size == 1:
            if pos + 16 > end:
                return
            size = struct.unpack(">Q", data[pos + 8:pos + 16])[0]
            head = 16
        elif size == 0:
            size = end - pos
        if size < head or pos + size > end:
            return
        yield kind, pos + head, pos + size
        pos += size


def _meta_children_start(data, start, end):
    """Where a ``meta`` box's children begin: QuickTime's is a plain container,
    ISO's (MP4) a full box with four bytes of version and flags first."""
    if end - start >= 8 and data[start + 4:start + 8] == b"hdlr":
        return start
    return start + 4


def _data_value(data, start, end):
    """The value of an ``ilst`` item's ``data`` box (str, int, float, or None)."""
    for kind, a, b in _boxes(data, start, end):
        if kind != b"data" or b - a < 8:
            continue
        type_code = int.from_bytes(data[a + 1:a + 4], "big")
        raw = data[a + 8:b]
        if type_code == 1:                       # UTF-8
            return raw.decode("utf-8", "replace").strip("\x00").strip()
        if type_code == 2:                       # UTF-16
            return raw.decode("utf-16-be", "replace").strip("\x00").strip()
        if type_code == 23 and len(raw) == 4:    # float32
            return struct.unpack(">f", raw)[0]
        if type_code == 24 and len(raw) == 8:    # float64
            return struct.unpack(">d", raw)[0]
        if type_code in (21, 22) and 1 <= len(raw) <= 8:   # signed / unsigned integer
            return int.from_bytes(raw, "big", signed=type_code == 21)
    return None


def _keyed_items(data, start, end):
    """``{key: value}`` of a QuickTime ``meta`` box's ``keys`` and ``ilst``."""
    keys, items = [], {}
    first = _meta_children_start(data, start, end)
    for kind, a, b in _boxes(data, first, end):
        if kind == b"keys" and b - a >= 8:
            count = struct.unpack(">I", data[a + 4:a + 8])[0]
            pos = a + 8
            for _ in range(count):
                if pos + 8 > b:
                    break
                size = struct.unpack(">I", data[pos:pos + 4])[0]
                if size < 8 or pos + size > b:
                    break
                keys.append(data[pos + 8:pos + size].decode("utf-8", "replace"))
                pos += size
        elif kind == b"ilst":
            for index, c, d in _boxes(data, a, b):
                items[int.from_bytes(index, "big")] = _data_value(data, c, d)
    return {keys[i - 1]: v for i, v in items.items() if 1 <= i <= len(keys)}


def _walk(data, start, end, found, xmp, depth=0):
    """Collect the keyed metadata (``found``, track-level first) and XMP packets."""
    if depth > 8:
        return
    for kind, a, b in _boxes(data, start, end):
        if kind == b"meta":
            for key, value in _keyed_items(data, a, b).items():
                found.setdefault(key, value)
            _walk(data, _meta_children_start(data, a, b), b, found, xmp, depth + 1)
        elif kind == b"XMP_":
            xmp.append(data[a:b])
        elif kind == b"uuid" and data[a:a + 16] == XMP_UUID:
            xmp.append(data[a + 16:b])
        elif kind in _CONTAINERS:
            _walk(data, a, b, found, xmp, depth + 1)


def _equivalent(value):
    """A 35 mm equivalent (mm) from a metadata value such as ``"26.00mm"``, or None."""
    if isinstance(value, (int, float)):
        mm = float(value)
    elif isinstance(value, str):
        m = _NUMBER.search(value)
        if not m:
            return None
        mm = float(m.group().replace(",", "."))
    else:
        return None
    lo, hi = EQUIVALENT_RANGE_MM
    return mm if lo <= mm <= hi else None


def _text(value):
    return value if isinstance(value, str) and value else None


def _top_level(f, size):
    """``(moov bytes, [XMP uuid payloads])`` of the open file ``f`` of ``size`` bytes."""
    moov, xmp = None, []
    pos = 0
    while pos + 8 <= size:
        f.seek(pos)
        head = f.read(16)
        if len(head) < 8:
            break
        box, kind = struct.unpack(">I4s", head[:8])
        skip = 8
        if box == 1:
            if len(head) < 16:
                break
            box, skip = struct.unpack(">Q", head[8:16])[0], 16
        elif box == 0:
            box = size - pos
        if box < skip or pos + box > size:
            break
        if kind == b"moov" and box <= MAX_MOOV_BYTES:
            f.seek(pos)
            moov = f.read(box)
        elif kind == b"uuid" and box - skip <= MAX_MOOV_BYTES:
            f.seek(pos + skip)
            if f.read(16) == XMP_UUID:      # other uuid boxes (a camera's own data) are not read
                xmp.append(f.read(box - skip - 16))
        pos += box
    return moov, xmp


def read_lens_metadata(path):
    """The 35 mm-equivalent focal length and lens a video file states.

    Parameters
    ----------
    path : str or os.PathLike
        An MP4 or QuickTime movie (other files give an empty result).

    Returns
    -------
    LensMetadata
        ``equivalent_mm`` None when the file does not state it; ``note`` says why.
    """
    path = os.fspath(path)
    try:
        size = os.path.getsize(path)
        with open(path, "rb") as f:
            moov, xmp = _top_level(f, size)
    except OSError as exc:
        return LensMetadata(note=f"could not read {os.path.basename(path)}: {exc.strerror or exc}")
    if moov is None:
        return LensMetadata(note=f"{os.path.basename(path)} is not an MP4 or QuickTime movie with a movie "
                                 "header, so it states no lens")
    found = {}
    _walk(moov, 8, len(moov), found, xmp)
    lens, make, model = (_text(found.get(k)) for k in (KEY_LENS_MODEL, KEY_MAKE, KEY_MODEL))
    mm, source = _equivalent(found.get(KEY_35MM)), "QuickTime metadata"
    if mm is None:
        source = "XMP"
        for packet in xmp:
            m = _XMP_35MM.search(packet.decode("utf-8", "replace"))
            if m:
                mm = _equivalent(m.group(1) or m.group(2))
                if mm is not None:
                    break
    found_what = LensMetadata(mm, lens, make, model, source if mm is not None else "")
    if mm is None:
        who = found_what.describe()
        note = (f"{os.path.basename(path)} does not state a 35 mm-equivalent focal length"
                + (f" (it says: {who})" if who else "")
                + "; iPhones from iOS 26 write it, or read it in the phone's camera app")
    else:
        note = (f"{os.path.basename(path)} states a {mm:g} mm equivalent lens ({source})"
                + (f": {found_what.describe()}" if found_what.describe() else ""))
    return LensMetadata(mm, lens, make, model, found_what.source, note)


def _child(data, start, end, kind):
    """``(start, end)`` of the first ``kind`` box among ``data[start:end]``'s, or None."""
    return next(((a, b) for k, a, b in _boxes(data, start, end) if k == kind), None)


def _video_track(moov):
    """``(trak, mdia)`` payloads ``((start, end), (start, end))`` of the first video track, or None."""
    for kind, a, b in _boxes(moov, 8, len(moov)):
        if kind != b"trak":
            continue
        mdia = _child(moov, a, b, b"mdia")
        hdlr = mdia and _child(moov, *mdia, b"hdlr")
        if hdlr and hdlr[1] - hdlr[0] >= 12 and moov[hdlr[0] + 8:hdlr[0] + 12] == b"vide":
            return (a, b), mdia
    return None


def _movie_box(path):
    """The bytes of the file's ``moov`` box, or None (not a movie, or unreadable)."""
    path = os.fspath(path)
    try:
        with open(path, "rb") as f:
            return _top_level(f, os.path.getsize(path))[0]
    except OSError:
        return None


def _video_track_header(moov):
    """The ``tkhd`` payload ``(start, end)`` of the movie's first video track, or None."""
    track = _video_track(moov)
    return track and _child(moov, *track[0], b"tkhd")


def read_display_rotation(path):
    """How a movie asks players to show its frames: its first video track's matrix.

    Returns
    -------
    (int, int, int) or None
        ``(rotation, width, height)``: the clockwise rotation (0, 90, 180 or 270
        degrees; a phone's portrait clip is stored on its side with 90) and the
        track's size before it (pixels); None when the file is not a movie with a
        video track, or its matrix is not a quarter-turn rotation.
    """
    moov = _movie_box(path)
    where = moov and _video_track_header(moov)
    if not where:
        return None
    a, b = where
    version = moov[a]
    matrix_at = a + (52 if version == 1 else 40)
    if matrix_at + 44 > b:
        return None
    m = struct.unpack(">9i", moov[matrix_at:matrix_at + 36])
    width, height = (v / 65536.0 for v in struct.unpack(">II", moov[matrix_at + 36:matrix_at + 44]))
    angle = math.degrees(math.atan2(m[1] / 65536.0, m[0] / 65536.0))
    quarter = int(round(angle / 90.0)) * 90 % 360
    if abs(angle - round(angle / 90.0) * 90) > 1.0 or m[0] * m[4] - m[1] * m[3] <= 0:
        return None             # a skew, or a mirror: no player turns by it alone
    return quarter, int(round(width)), int(round(height))


def read_frame_durations(path):
    """How long each frame of a movie's first video track lasts (its ``stts`` table).

    Returns
    -------
    (float, float, int) or None
        ``(shortest, longest, frames)``: the shortest and longest frame duration
        (seconds) and the number of frames; None when the file is not a movie with a
        video track.  A phone records at a variable rate (longest well above
        shortest); a constant-rate file has them equal.
    """
    moov = _movie_box(path)
    track = moov and _video_track(moov)
    if not track:
        return None
    mdia = track[1]
    mdhd = _child(moov, *mdia, b"mdhd")
    minf = _child(moov, *mdia, b"minf")
    stbl = minf and _child(moov, *minf, b"stbl")
    stts = stbl and _child(moov, *stbl, b"stts")
    if not (mdhd and stts) or stts[1] - stts[0] < 8:
        return None
    a = mdhd[0]
    at = a + (20 if moov[a] == 1 else 12)
    if at + 4 > mdhd[1]:
        return None
    timescale = struct.unpack(">I", moov[at:at + 4])[0]
    count = struct.unpack(">I", moov[stts[0] + 4:stts[0] + 8])[0]
    entries = []
    for i in range(count):
        p = stts[0] + 8 + 8 * i
        if p + 8 > stts[1]:
            break
        n, delta = struct.unpack(">II", moov[p:p + 8])
        if n:
            entries.append((n, delta))
    if not timescale or not entries:
        return None
    deltas = [d for _, d in entries]
    # the last sample's duration is often a muxer's guess: leave it out when there are more
    if len(entries) > 1 and entries[-1][0] == 1:
        deltas = deltas[:-1]
    return min(deltas) / timescale, max(deltas) / timescale, sum(n for n, _ in entries)
