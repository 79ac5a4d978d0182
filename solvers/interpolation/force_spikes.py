"""One-frame spikes of the solved vertical contact force, for the diagnostics.

Without ``Settings.force_rate_weight`` the contact forces can jump to several body
weights for a single frame next to a contact change (a heel strike, a heel or toe
lifting; docs/design/interpolation.md, "Single-frame force impulses"): the forces are
free frame by frame, and the centre of mass path the images allow (a foot held on the
floor a frame too early pulls the body down by up to a centimetre, measured) is
explained by a one-frame push.  Such a frame is not a measurement: the result says
where they are and how to get smooth forces instead.  The first contact frame after a
flight is left out: a landing is an impact, and at video rates its impulse falls in
one frame.
"""

import numpy as np

__all__ = ["force_spikes", "SPIKE_MIN_BW", "SPIKE_RATIO", "SPIKE_MARGIN_BW"]

# a spike: at least this many body weights ...
SPIKE_MIN_BW = 2.0
# ... at least this many times both neighbours ...
SPIKE_RATIO = 2.0
# ... and this many body weights above the larger of them
SPIKE_MARGIN_BW = 0.75


def force_spikes(vertical_bw, touching):
    """Frames whose vertical contact force stands out from both neighbours.

    Parameters
    ----------
    vertical_bw : ndarray, shape (F,)
        Total vertical contact force per frame, in body weights.
    touching : ndarray of bool, shape (F,)
        Whether any contact is active at the frame.

    Returns
    -------
    list of int
        Indices into the frames, in order.
    """
    v = np.asarray(vertical_bw, float)
    touching = np.asarray(touching, bool)
    if v.ndim != 1 or touching.shape != v.shape:
        raise ValueError(f"vertical_bw, touching: expected two arrays of shape (F,), got {v.shape} "
                         f"and {touching.shape}")
    out = []
    for t in range(1, len(v) - 1):
        if not touching[t - 1] and touching[t]:
            continue                       # a landing's impact
        neighbour = max(v[t - 1], v[t + 1], 0.0)
        if v[t] >= SPIKE_MIN_BW and v[t] >= SPIKE_RATIO * neighbour and v[t] - neighbour >= SPIKE_MARGIN_BW:
            out.append(t)
    return out
