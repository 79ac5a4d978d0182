"""The keyframe stage's prior on the key poses' joint angles.

With 36 image rows for 37 coordinates per keyframe, what the annotations
leave loose (mostly depth along the rays) goes wherever the noise puts it.
The prior says which poses people take:

* a Gaussian over the spine, neck and limb angles, learnt from recorded
  motion (``pose_prior.json``, written by ``tools/learn_pose_prior.py``: 212
  frames of 106 CMU motion-capture clips from 56 subjects, mirrored; not the
  subject whose clip the benchmarks measure on), and
* narrow pulls to rest on the head's nod and twist, which it does not learn
  (:data:`REST_PRIOR_DEG`).

An actor whose poses are not everyday or athletic ones (contortion, a person
lying, random test poses) declares ``pose_prior = "minimal"``: then only the
narrow pulls to rest of :data:`MINIMAL_PRIOR_DEG` apply, the whole prior
before the learnt one.  The learnt prior costs such poses a lot: on the
tests' random key poses at 1 px, 6.4 cm against 4.5 cm
(``docs/design/keyframes.md``, "A pose prior learnt from motion data" and
"Session 9").

Both are scaled by the annotation precision: the image term is in pixels, so
the prior's precision is multiplied by ``sigma_px ** 2`` (the Bayesian
weighting of a Gaussian prior against Gaussian pixel noise), and exact
annotations get no prior at all, so exact recovery still holds.
"""

import json
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from ..formats.capture_parse import POSE_PRIORS as KINDS
from ..skeleton import DOF_NAMES, N_DOFS

__all__ = ["PosePrior", "pose_prior", "learnt_gaussian", "REST_PRIOR_DEG", "MINIMAL_PRIOR_DEG",
           "REGULARISATION_DEG", "KINDS"]

DATA = Path(__file__).with_name("pose_prior.json")
# Standard deviation (degrees, at 1 px of annotation noise) of the pull to rest
# of the dofs the learnt Gaussian leaves out.  12 degrees is the width chosen
# when this was the whole prior (``docs/design/keyframes.md``, "Second pass on
# issue 3"): wider let a head nod 30 degrees towards the camera fit 2 px of
# noise, narrower contradicted the recordings.
REST_PRIOR_DEG = {"head.nod": 12.0, "neck.twist": 12.0}
# The minimal prior: dofs whose range in everyday and athletic motion is small
# (head and neck against the thorax, the spine's twist and side bend, the
# thighs' twist, the feet's toe-out), pulled to rest.  8 degrees (4 at 2 px)
# contradicted the recordings (a -8 degree head nod, a 10 degree toe-out) and
# was worse on the CMU jumps; 12 did better at 2 px than the 16 first chosen.
MINIMAL_PRIOR_DEG = {name: 12.0 for name in (
    "head.nod", "neck.flex", "neck.bend", "neck.twist", "back.twist", "back.bend",
    "femur.L.twist", "femur.R.twist", "metatarsal.L.toe_out", "metatarsal.R.toe_out")}
# Added to the learnt covariance's diagonal: the clips do not cover every pose
# a person takes, and a coordinate they never move (numerically) must not be
# pinned.
REGULARISATION_DEG = 2.0


@dataclass(frozen=True)
class PosePrior:
    """A quadratic prior on each keyframe's coordinates.

    ``cost(q) = 0.5 * sum_k [ sum_i w_i q[k, i]^2
    + (q[k, g] - mean)^T precision (q[k, g] - mean) ]``

    Attributes
    ----------
    rest_weight : ndarray (37,)
        Weight (1/rad^2) of each dof's pull to 0; 0 for none.
    index : ndarray (n,) of int
        The dofs of the Gaussian term.
    mean : ndarray (n,)
        Its mean (rad).
    precision : ndarray (n, n)
        Its precision (1/rad^2), scaled by the annotation precision.
    """

    rest_weight: np.ndarray
    index: np.ndarray
    mean: np.ndarray
    precision: np.ndarray

    def cost(self, q):
        """Prior cost of poses ``q`` (K, 37)."""
        d = q[:, self.index] - self.mean
        return 0.5 * float(np.sum(self.rest_weight * q * q) + np.sum((d @ self.precision) * d))

    def gradient(self, q):
        """d cost / d q, shape (K, 37)."""
        g = self.rest_weight * q
        g[:, self.index] += (q[:, self.index] - self.mean) @ self.precision
        return g

    def hessian_block(self):
        """The (37, 37) Hessian block of every keyframe (the cost is quadratic)."""
        H = np.diag(self.rest_weight)
        H[np.ix_(self.index, self.index)] += self.precision
        return H


@lru_cache(maxsize=None)
def learnt_gaussian(path=DATA):
    """``(index, mean, covariance)`` of the learnt prior, regularised.

    Raises ValueError naming the file when it is missing or malformed.
    """
    try:
        doc = json.loads(Path(path).read_text())
        index = np.array([DOF_NAMES.index(n) for n in doc["dofs"]])
        mean = np.asarray(doc["mean_rad"], float)
        cov = np.asarray(doc["covariance_rad2"], float)
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise ValueError(f"pose prior {path}: {exc}; regenerate it with tools/learn_pose_prior.py") from exc
    n = len(index)
    if mean.shape != (n,) or cov.shape != (n, n) or not np.all(np.isfinite(cov)):
        raise ValueError(f"pose prior {path}: mean and covariance do not match its {n} dofs")
    cov = 0.5 * (cov + cov.T) + np.eye(n) * np.deg2rad(REGULARISATION_DEG) ** 2
    return index, mean, cov


def pose_prior(annotation_sigma_px, kind="learnt"):
    """The prior for annotations good to ``annotation_sigma_px`` (pixels).

    Parameters
    ----------
    annotation_sigma_px : float
        One standard deviation of the annotations (pixels); 0 for exact ones.
    kind : {"learnt", "minimal"}
        The actor's ``pose_prior``.

    Returns
    -------
    PosePrior or None
        None (no prior) for exact annotations.
    """
    if kind not in KINDS:
        raise ValueError(f"pose_prior: expected one of {KINDS}, got {kind!r}")
    s = float(annotation_sigma_px)
    if not s > 0:
        return None
    rest = np.zeros(N_DOFS)
    for name, deg in (REST_PRIOR_DEG if kind == "learnt" else MINIMAL_PRIOR_DEG).items():
        rest[DOF_NAMES.index(name)] = (s / np.deg2rad(deg)) ** 2
    if kind == "minimal":
        return PosePrior(rest, np.zeros(0, int), np.zeros(0), np.zeros((0, 0)))
    index, mean, cov = learnt_gaussian()
    return PosePrior(rest, index, mean, s * s * np.linalg.inv(cov))
