"""Zero-lag low-pass filtering of sampled series (the benchmarks' references and the
add-on's torque exports filter the same way)."""

import numpy as np

__all__ = ["lowpass"]


def lowpass(x, rate_hz, cutoff_hz, axis=0):
    """Zero-lag 4th-order Butterworth: 2nd order run forwards and backwards.

    Parameters
    ----------
    x : array_like
        Samples, uniformly spaced along ``axis``.
    rate_hz : float
        Sampling rate (Hz).
    cutoff_hz : float or None
        Cut-off (Hz), in (0, rate_hz / 2); None returns ``x`` as floats.

    Raises
    ------
    ValueError
        ``cutoff_hz`` outside (0, rate_hz / 2), or fewer samples along ``axis``
        than the forward-backward pass needs (10).
    """
    from scipy.signal import butter, filtfilt

    x = np.asarray(x, float)
    if cutoff_hz is None:
        return x
    if not 0 < cutoff_hz < 0.5 * rate_hz:
        raise ValueError(f"lowpass_hz: {cutoff_hz:g} Hz must be between 0 and half the data rate "
                         f"({0.5 * rate_hz:g} Hz)")
    b, a = butter(2, cutoff_hz / (0.5 * rate_hz))
    pad = 3 * max(len(a), len(b))
    if x.shape[axis] <= pad:
        raise ValueError(f"lowpass_hz: {x.shape[axis]} samples are too few to filter (more than "
                         f"{pad} are needed)")
    return filtfilt(b, a, x, axis=axis)
