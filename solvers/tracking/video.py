"""Read the frames of a clip range from the capture's video with OpenCV."""

import cv2

from ..formats import DocumentError
from ..formats.video import ROTATE_CODES, open_stored, video_frame_index

__all__ = ["read_frames"]


def read_frames(path, first, last, width, height, rotation_deg=0):
    """Yield ``(frame_number, bgr_image)`` for clip frames ``first..last`` in order.

    Parameters
    ----------
    path : str
        Video file.
    first, last : int
        Inclusive range of clip frame numbers (clip frame ``f`` is the file's
        frame ``f - 1``, as in Blender with no frame offset).
    width, height : int
        The size the capture says; a frame of another size is an error.
    rotation_deg : {0, 90, 180, 270}
        Clockwise rotation from the file's stored frames to the capture's pixels
        (``solvers.formats.video.video_rotation``): a phone's portrait clip as Blender
        shows it.

    Raises
    ------
    DocumentError
        On ``video.path``: the file does not open, a frame in the range cannot
        be read (the file is shorter than the capture says), or a frame has
        another size.
    """
    cap = open_stored(path)
    try:
        if not cap.isOpened():
            raise DocumentError("video.path", f"cannot open the video {path!r} (missing file or a "
                                              "format OpenCV cannot read)")
        start = video_frame_index(first)
        if start > 0:
            cap.set(cv2.CAP_PROP_POS_FRAMES, start)
            if int(round(cap.get(cv2.CAP_PROP_POS_FRAMES))) != start:
                # some containers cannot seek: read through instead
                cap.release()
                cap = open_stored(path)
                for k in range(start):
                    if not cap.grab():
                        raise DocumentError("video.path", f"the video ends before frame {first} "
                                                          f"(it has {k} frames); check video.frame_start")
        for f in range(first, last + 1):
            ok, img = cap.read()
            if not ok or img is None:
                raise DocumentError("video.path", f"frame {f} cannot be read: the video ends at frame "
                                                  f"{f - 1} or is damaged; check video.frame_end")
            if rotation_deg:
                img = cv2.rotate(img, ROTATE_CODES[rotation_deg])
            if img.shape[:2] != (height, width):
                raise DocumentError("video.path", f"frame {f} is {img.shape[1]}x{img.shape[0]} but the "
                                                  f"capture says {width}x{height}")
            yield f, img
    finally:
        cap.release()
