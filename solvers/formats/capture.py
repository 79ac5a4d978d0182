"""The capture (``videomocap.capture/1``) as typed Python objects.

What the user annotated on a video plus what is known of the camera.  Parse
with :func:`~solvers.formats.parse_capture` / :func:`~solvers.formats.load_capture`;
these classes only hold data and answer simple questions about it.
"""

import os
from dataclasses import dataclass, field as dc_field

import numpy as np

from ..names import POINTS
from ._actors import ActorsByName
from ._equality import ValueEquality
from .camera import Camera

__all__ = ["CAPTURE_FORMAT", "Video", "Observations", "Contact", "Actor", "Capture"]

CAPTURE_FORMAT = "videomocap.capture/1"

# Blender's clip frame f is the video's 0-based frame f - VIDEO_FIRST_FRAME.
VIDEO_FIRST_FRAME = 1


@dataclass(eq=False)
class Video(ValueEquality):
    """The image sequence the capture was annotated on.

    Attributes
    ----------
    path : str or None
        Video file, relative to the capture file's folder unless absolute;
        needed only by the tracker.
    width, height : int
        Image size in pixels.
    fps : float
        Frames per second.
    frame_start, frame_end : int
        Inclusive range of the clip's frame numbers.
    extra : dict
        Unknown fields, written back unchanged.
    rotation_deg : int or None
        The clockwise rotation (0, 90, 180 or 270 degrees) that turns the file's
        stored frames into the pixels the capture was annotated in: the display
        rotation a phone records, when the annotating tool applied it (an
        extension, ``docs/formats.md``).  None: decided from the file
        (``solvers.formats.video.video_rotation``).
    """

    path: str | None
    width: int
    height: int
    fps: float
    frame_start: int
    frame_end: int
    extra: dict = dc_field(default_factory=dict)
    rotation_deg: int | None = None

    @property
    def frames(self):
        """``range`` of the clip's frame numbers."""
        return range(self.frame_start, self.frame_end + 1)

    @property
    def dt(self):
        """Time between frames in seconds."""
        return 1.0 / self.fps


@dataclass(frozen=True, eq=False)
class Observations(ValueEquality):
    """2D observations of points, one row each, sorted by (frame, point).

    Attributes
    ----------
    frame : ndarray of int64, shape (N,)
    point : ndarray of int64, shape (N,)
        Index into ``names.POINTS``.
    uv : ndarray of float64, shape (N, 2)
        Pixels, origin at the image's top-left corner, v down.
    source : ndarray of str (numpy unicode), shape (N,)
        ``"key"``, ``"track"`` or ``"drag"``.
    weight : ndarray of float64, shape (N,)
        Scale of the observation's image term (default 1).

    Notes
    -----
    Construction sorts the rows (stably) so that :meth:`at` is a binary search.
    """

    frame: np.ndarray
    point: np.ndarray
    uv: np.ndarray
    source: np.ndarray
    weight: np.ndarray = None

    def __post_init__(self):
        frame = np.asarray(self.frame, dtype=np.int64).reshape(-1)
        n = len(frame)
        point = np.asarray(self.point, dtype=np.int64).reshape(-1)
        uv = np.asarray(self.uv, dtype=float)
        if n == 0 and uv.size == 0:
            uv = uv.reshape(0, 2)
        # dtype=str, not a fixed width: a wrong source must stay wrong, not be truncated
        source = np.asarray(self.source, dtype=str).reshape(-1)
        weight = (np.ones(n) if self.weight is None
                  else np.asarray(self.weight, dtype=float).reshape(-1))
        if uv.shape != (n, 2) or not len(point) == len(source) == len(weight) == n:
            raise ValueError("observation arrays must have N rows (uv N x 2): "
                             f"frame {n}, point {len(point)}, uv {uv.shape}, source {len(source)}, "
                             f"weight {len(weight)}")
        order = np.lexsort((point, frame))
        for name, arr in (("frame", frame), ("point", point), ("uv", uv), ("source", source),
                          ("weight", weight)):
            object.__setattr__(self, name, arr[order])

    @classmethod
    def empty(cls):
        """Return zero observations."""
        return cls(np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros((0, 2)), np.zeros(0, str))

    @classmethod
    def concat(cls, *parts):
        """Return the rows of all ``parts`` together."""
        if not parts:
            return cls.empty()
        return cls(*(np.concatenate([getattr(p, name) for p in parts])
                     for name in ("frame", "point", "uv", "source", "weight")))

    def __len__(self):
        return len(self.frame)

    def select(self, mask):
        """Return the rows where ``mask`` (bool (N,) or index array) holds."""
        return Observations(self.frame[mask], self.point[mask], self.uv[mask], self.source[mask],
                            self.weight[mask])

    def at(self, frame):
        """Return the rows at ``frame``."""
        lo, hi = np.searchsorted(self.frame, [frame, frame + 1])
        return self.select(slice(lo, hi))

    def point_names(self):
        """Return the point name of each row."""
        return [POINTS[i] for i in self.point]


@dataclass(frozen=True)
class Contact:
    """A contact constraint over an inclusive frame range.

    Attributes
    ----------
    kind : str
        ``"ground"`` (foot sole on z = 0), ``"fixed"`` (point stationary at an
        unknown location) or ``"distance"`` (two points at a constant distance).
    points : tuple of str
        One point for ground and fixed contacts, two for distance contacts.
    start, end : int
        Inclusive frame range.
    """

    kind: str
    points: tuple
    start: int
    end: int

    @property
    def point(self):
        """The point of a ground or fixed contact."""
        if len(self.points) != 1:
            raise AttributeError(f"a {self.kind} contact has two points; use .points")
        return self.points[0]

    @property
    def frames(self):
        """``range`` of the frames in contact."""
        return range(self.start, self.end + 1)

    def active(self, frame):
        """Return True when the contact holds at ``frame``."""
        return self.start <= frame <= self.end


@dataclass(eq=False)
class Actor(ValueEquality):
    """One person in the video and the user's annotations of them.

    Attributes
    ----------
    name : str
    mass_kg : float
    height_m : float or None
        Standing height; None when unknown.
    keyframes : list of int
        Sorted, at least two; the first and last bound the reconstruction.
    observations : Observations
    bone_directions : dict of int to dict of str to str
        ``{frame: {bone: "parent_closer" | "child_closer" | "parallel"}}``.
    contacts : list of Contact
    track_points : list of str
        Points the 2D tracker follows between keyframes.
    extra : dict
        Unknown fields, written back unchanged.
    annotation_sigma_px : float or None
        How precisely the keyframe points were placed (pixels, one standard
        deviation); None: the solvers assume 2 px (points clicked by hand).
        0 declares exact annotations (generated scenes).
    pose_prior : str or None
        Which poses the keyframe stage expects: ``"learnt"`` (everyday and
        athletic motion, a prior learnt from recorded motion) or ``"minimal"``
        (unusual poses: only the head, neck, spine and thigh twist are pulled
        to rest); None: ``"learnt"``.
    sole_heights_m : dict or None
        ``{"ankle": m, "toe": m}`` (either key may be absent): the heel's height
        below the ankle point and the ball of the foot's below the toe point as
        the actor stands in the clip, footwear included, when known; None: the
        solvers estimate them from an anthropometric default.
    footwear_lift_m : dict or None
        ``{"ankle": m, "toe": m}`` (either key may be absent, never one that
        ``sole_heights_m`` gives): how far the footwear lifts the heel and the
        ball above the bare foot; the solvers add it to their anthropometric
        estimate (at ``height_m`` when given, else at the solved size). None:
        bare feet.
    """

    name: str
    mass_kg: float
    height_m: float | None
    keyframes: list
    observations: Observations = dc_field(default_factory=Observations.empty)
    bone_directions: dict = dc_field(default_factory=dict)
    contacts: list = dc_field(default_factory=list)
    track_points: list = dc_field(default_factory=list)
    extra: dict = dc_field(default_factory=dict)
    annotation_sigma_px: float | None = None
    pose_prior: str | None = None
    sole_heights_m: dict | None = None
    footwear_lift_m: dict | None = None

    @property
    def frames(self):
        """``range`` from the first to the last keyframe (the frames to reconstruct)."""
        return range(self.keyframes[0], self.keyframes[-1] + 1)

    def observations_at(self, frame):
        """Return the observations at ``frame``.

        Returns
        -------
        point : ndarray of int, shape (n,)
            Indices into ``names.POINTS``.
        uv : ndarray, shape (n, 2)
        source : ndarray of str, shape (n,)
        weight : ndarray, shape (n,)
        """
        o = self.observations.at(frame)
        return o.point, o.uv, o.source, o.weight

    def uv_at(self, frame, sources=("key", "drag", "track")):
        """Return the (18, 2) image positions at ``frame``, NaN where unobserved.

        Parameters
        ----------
        sources : sequence of str
            Sources to use; when several observe a point, the one listed first wins.
        """
        out = np.full((len(POINTS), 2), np.nan)
        point, uv, source, _ = self.observations_at(frame)
        for s in reversed(tuple(sources)):
            m = source == s
            out[point[m]] = uv[m]
        return out

    def keyframe_uv(self, frame):
        """Return the (18, 2) annotated positions at keyframe ``frame``, NaN where unannotated.

        ``"key"`` annotations are used; a ``"drag"`` correction fills a point
        without one.

        Raises
        ------
        ValueError
            ``frame`` is not a keyframe.
        """
        if frame not in self.keyframes:
            raise ValueError(f"frame {frame} is not a keyframe of actor {self.name!r}")
        return self.uv_at(frame, ("key", "drag"))

    def contacts_at(self, frame):
        """Return the contacts that hold at ``frame``."""
        return [c for c in self.contacts if c.active(frame)]

    def bone_directions_at(self, frame):
        """Return ``{bone: direction}`` at ``frame`` (empty when none)."""
        return dict(self.bone_directions.get(frame, {}))


@dataclass(eq=False)
class Capture(ActorsByName, ValueEquality):
    """A parsed capture document.

    Attributes
    ----------
    video : Video
    camera : Camera
    actors : list of Actor
    base_dir : str
        Folder relative video paths are resolved against (the capture file's).
    extra : dict
        Unknown top-level fields, written back unchanged.
    """

    video: Video
    camera: Camera
    actors: list
    base_dir: str = "."
    extra: dict = dc_field(default_factory=dict)

    def video_file(self):
        """Return the absolute path of the video file, or None when there is none."""
        if not self.video.path:
            return None
        return os.path.abspath(os.path.join(self.base_dir, os.path.expanduser(self.video.path)))
