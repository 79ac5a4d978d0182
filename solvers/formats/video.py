"""Check that a capture's video file exists and matches the capture."""

from ..video_metadata import read_frame_durations
from ._fields import show
from .capture import VIDEO_FIRST_FRAME
from .errors import DocumentError

__all__ = ["validate_video", "video_frame_index", "video_rotation", "varying_frame_durations", "open_stored",
           "ROTATE_CODES", "VARIABLE_RATE_RATIO"]

# a frame lasting this much longer than the shortest is a dropped or held frame, not jitter
VARIABLE_RATE_RATIO = 1.5
# cv2.rotate's codes for a clockwise rotation (degrees); filled on first use (cv2 is heavy)
ROTATE_CODES = {}


def video_frame_index(frame):
    """Return the 0-based index in the video file of the clip's frame number ``frame``."""
    return int(frame) - VIDEO_FIRST_FRAME


def varying_frame_durations(path):
    """``(shortest, longest)`` frame duration (seconds) of a movie whose frame rate varies: a
    frame lasts :data:`VARIABLE_RATE_RATIO` times the shortest or more (a phone's held or
    dropped frame); None for a constant rate, or a file that is not a movie."""
    durations = read_frame_durations(path)
    if durations is None or not durations[0] > 0 or durations[1] < VARIABLE_RATE_RATIO * durations[0]:
        return None
    return durations[0], durations[1]


def open_stored(path):
    """``cv2.VideoCapture`` of ``path`` giving the file's frames as stored, whatever display
    rotation it records (OpenCV would otherwise apply it or not, by version and backend)."""
    import cv2

    if not ROTATE_CODES:
        ROTATE_CODES.update({90: cv2.ROTATE_90_CLOCKWISE, 180: cv2.ROTATE_180,
                             270: cv2.ROTATE_90_COUNTERCLOCKWISE})
    cap = cv2.VideoCapture(path)
    if cap.isOpened():
        cap.set(cv2.CAP_PROP_ORIENTATION_AUTO, 0)
    return cap


def _stored(cap):
    """``(width, height, display rotation)`` of an opened file: its stored frame size and
    the clockwise rotation (0/90/180/270) its metadata asks players to apply."""
    import cv2

    width = int(round(cap.get(cv2.CAP_PROP_FRAME_WIDTH)))
    height = int(round(cap.get(cv2.CAP_PROP_FRAME_HEIGHT)))
    meta = cap.get(cv2.CAP_PROP_ORIENTATION_META)
    display = int(round(meta / 90.0)) * 90 % 360 if meta == meta else 0
    return width, height, display


def _rotation(video, width, height, display):
    """The clockwise rotation from the stored frames to the capture's pixels.

    The capture's ``rotation_deg`` when given (the add-on writes what Blender showed).
    Otherwise a quarter turn the file records is taken as applied when the capture's size
    is the turned one: Blender from 4.4 turns a phone's portrait clip upright, 4.2 and 4.3
    show it as stored (measured, ``docs/design/tracking.md``, "Session 26").  A half turn leaves the size
    alone, so without the field it is not applied.
    """
    if video.rotation_deg is not None:
        return int(video.rotation_deg)
    if display in (90, 270) and width != height and (video.width, video.height) == (height, width):
        return display
    return 0


def video_rotation(capture):
    """The clockwise rotation (degrees) that turns the capture's video file's stored frames
    into the capture's pixels (:func:`_rotation`); 0 when the file does not open."""
    path = capture.video_file()
    if path is None:
        return 0
    cap = open_stored(path)
    try:
        if not cap.isOpened():
            return 0
        return _rotation(capture.video, *_stored(cap))
    finally:
        cap.release()


def validate_video(capture, log=None):
    """Open the capture's video with OpenCV and check it against ``video``.

    The video must open and have the capture's width and height, and its
    frames must include ``frame_start..frame_end`` (clip frame f is the file's
    frame f - 1, as in Blender with no frame offset).

    Parameters
    ----------
    capture : Capture
    log : solvers.log.Log, optional
        Receives a warning when the frame rates differ.

    Returns
    -------
    int
        The number of frames OpenCV reports (0 when the container does not say).

    Raises
    ------
    DocumentError
        On path ``video.path``: no path, the file is missing or unreadable, or it
        does not match the capture.
    """
    import cv2  # heavy: only the tracker and `track` need it

    v = capture.video
    path = capture.video_file()
    if path is None:
        raise DocumentError("video.path", "missing: the tracker needs the video file; set video.path "
                                          "(relative to the capture file's folder)")
    cap = open_stored(path)
    try:
        if not cap.isOpened():
            raise DocumentError("video.path", f"cannot open the video {show(path, 120)} (missing file or "
                                              "a format OpenCV cannot read)")
        width, height, display = _stored(cap)
        count = int(round(cap.get(cv2.CAP_PROP_FRAME_COUNT)))
        fps = float(cap.get(cv2.CAP_PROP_FPS))
    finally:
        cap.release()
    rotation = _rotation(v, width, height, display)
    shown = (height, width) if rotation in (90, 270) else (width, height)
    if shown != (v.width, v.height):
        turned = (f" ({shown[0]}x{shown[1]} turned {rotation} degrees, video.rotation_deg)" if rotation else
                  f" (its metadata asks for a {display} degree turn)" if display else "")
        raise DocumentError("video.path", f"the video is {width}x{height}{turned} but the capture says "
                                          f"{v.width}x{v.height} (video.width, video.height); "
                                          "annotations must be in the video's own pixels")
    first, last = video_frame_index(v.frame_start), video_frame_index(v.frame_end)
    if first < 0 or (count > 0 and last >= count):
        frames = (f"frames {VIDEO_FIRST_FRAME}..{count - 1 + VIDEO_FIRST_FRAME}" if count > 0
                  else f"its first frame numbered {VIDEO_FIRST_FRAME}")
        raise DocumentError("video.path", f"the video has {frames} but the capture spans "
                                          f"{v.frame_start}..{v.frame_end} (video.frame_start, video.frame_end)")
    durations = varying_frame_durations(path) if log is not None else None
    if durations is not None:
        log.warning(f"the video's frame rate varies (frames last {1000 * durations[0]:.0f} to "
                    f"{1000 * durations[1]:.0f} ms, as phones record): the tracker reads frames in order, "
                    "so after a long frame its images may drift from the annotating tool's frame numbers; "
                    "convert the video to a constant rate (e.g. ffmpeg -i IN -vf fps=30 OUT.mp4) and "
                    "annotate that")
    if log is not None and fps > 0 and abs(fps - v.fps) > 0.01 * v.fps:
        log.warning(f"the video runs at {fps:g} fps but the capture says {v.fps:g} (video.fps); "
                    "the capture's rate is used for the physics")
    return count
