"""One-frame spikes of the vertical contact force (solvers.interpolation.force_spikes)."""

import numpy as np
import pytest

from solvers.interpolation.force_spikes import force_spikes


def test_a_push_off_spike_is_found_and_a_landing_is_not():
    v = np.array([1.0, 1.3, 0.0, 7.9, 0.0, 0.0, 8.1, 0.2, 2.3, 1.7])
    touching = np.array([1, 1, 1, 1, 0, 0, 1, 1, 1, 1], bool)
    # frame 3: the last contact frame before the flight; frame 6: the landing's impact
    assert force_spikes(v, touching) == [3]


def test_smooth_forces_and_broad_peaks_are_not_spikes():
    t = np.linspace(0.0, 1.0, 40)
    touching = np.ones(40, bool)
    assert force_spikes(1.0 + 1.5 * np.sin(np.pi * t), touching) == []        # 2.5 BW, broad
    v = np.ones(40)
    v[20] = 1.8                                                                 # below 2 BW
    assert force_spikes(v, touching) == []
    v[20] = 2.4                                                                 # 2.4 BW on 1.0
    assert force_spikes(v, touching) == [20]
    v[21] = 1.5                                                                 # not twice 1.5
    assert force_spikes(v, touching) == []


def test_shapes_must_agree():
    with pytest.raises(ValueError, match="vertical_bw, touching"):
        force_spikes(np.ones(5), np.ones(4, bool))
