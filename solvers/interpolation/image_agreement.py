"""Segments where the physically valid motion and the images disagree, for the diagnostics.

The solve holds physics exactly and fits the images as well as physics lets it.  Where
the contacts marked cannot explain what the images show, it still converges, to a
motion centimetres off: a cartwheel whose hands on the floor are not marked is solved
as a 0.6 s flight along a parabola the images do not follow (DeepMimic's cartwheel,
table 1's setting, true key poses: 13.9 cm from the recording, ``converged``).  The
sign is the reprojection: the 75th percentile over a frame's observed points (two or
three tracks of eleven on the wrong limb do not move it), averaged over a segment.
Measured (``benchmarks/interpolation.py``'s scenes, 2 px noise, true and estimated key
poses): CMU, the jump, the run and the walk 2.8-4.7 px per segment (seeds 0 and 1); the
cartwheel without its hands 16.1 px (true key poses), with them marked 4.0 (true) and 4.3
(estimated; 9.8 while its turn went the wrong way round, ``turns.py``); the DeepMimic
backflip, whose recorded flight is not ballistic (its centre of mass 20 m/s^2 from g),
10.7 px.
"""

import numpy as np

__all__ = ["disagreements", "DISAGREEMENT_FACTOR", "PERCENTILE"]

# a segment disagrees when the 75th percentile of its points' reprojection, averaged
# over its frames, passes this many times the expected noise (``Settings.noise_px``)
DISAGREEMENT_FACTOR = 4.0
PERCENTILE = 75


def _span(frames, mask):
    """First and last frame number where ``mask`` holds, or None."""
    idx = np.flatnonzero(mask)
    return None if len(idx) == 0 else [int(frames[idx[0]]), int(frames[idx[-1]])]


def disagreements(per_point_px, frames, segments, touching, noise_px):
    """Segments whose motion reprojects far from the images.

    Parameters
    ----------
    per_point_px : ndarray, shape (F, P)
        Reprojection error (px) of every observed point per frame; NaN where the
        point is not observed.
    frames : ndarray of int, shape (F,)
        Frame numbers.
    segments : list of (int, int)
        First and last frame number of every segment.
    touching : ndarray of bool, shape (F,)
        Whether a contact is marked at the frame.
    noise_px : float
        Expected pixel noise of the observations.

    Returns
    -------
    list of dict
        Per disagreeing segment, in order: ``frames`` (the segment),
        ``reprojection_px_p75`` (the 75th percentile of the points' reprojection,
        averaged over its frames), ``stretch`` (the first and last of its frames
        whose percentile passes the threshold) and
        ``airborne`` (the first and last frame of the segment's runs without a
        contact marked that reach into the stretch, or None).
    """
    e = np.asarray(per_point_px, float)
    frames = np.asarray(frames)
    touching = np.asarray(touching, bool)
    if e.ndim != 2 or frames.shape != (len(e),) or touching.shape != (len(e),):
        raise ValueError(f"per_point_px, frames, touching: expected shapes (F, P), (F,), (F,), got "
                         f"{e.shape}, {frames.shape} and {touching.shape}")
    if not noise_px > 0:
        raise ValueError(f"noise_px: must be positive, got {noise_px}")
    limit = DISAGREEMENT_FACTOR * float(noise_px)
    seen = np.isfinite(e).any(axis=1)
    level = np.full(len(e), np.nan)
    level[seen] = np.nanpercentile(e[seen], PERCENTILE, axis=1)
    out = []
    for a, b in segments:
        inside = (frames >= a) & (frames <= b) & seen
        if not inside.any():
            continue
        value = float(np.mean(level[inside]))
        if value <= limit:
            continue
        far = inside & (level > limit)
        stretch = _span(frames, far)
        out.append({"frames": [int(a), int(b)], "reprojection_px_p75": round(value, 2), "stretch": stretch,
                    "airborne": _span(frames, _runs_hit(~touching & (frames >= a) & (frames <= b), far))})
    return out


def _runs_hit(mask, hit):
    """``mask`` with only its runs of True that contain a True of ``hit``."""
    out = np.zeros_like(mask)
    d = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    for i, j in zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1)):
        if hit[i:j].any():
            out[i:j] = True
    return out
