"""The zero-lag low-pass the benchmarks and the torque exports share, and the cut-off an
OpenSim inverse-dynamics setup applies."""

import numpy as np
import pytest

from solvers.filters import lowpass
from solvers.scenes.opensim import id_coordinates_lowpass


def test_lowpass_keeps_the_slow_part_removes_the_fast_part_without_lag():
    t = np.arange(120) / 60.0
    slow, fast = np.sin(2 * np.pi * 1.0 * t), 0.5 * np.sin(2 * np.pi * 20.0 * t)
    y = lowpass(np.stack([slow + fast, 2 * slow], axis=1), 60.0, 6.0)
    inner = slice(20, -20)                     # away from the ends' transients
    assert np.abs(y[inner, 0] - slow[inner]).max() < 0.02
    assert np.abs(y[inner, 1] - 2 * slow[inner]).max() < 0.02
    assert np.array_equal(lowpass(slow, 60.0, None), slow)


@pytest.mark.parametrize("rate, cutoff, n, fragment", [
    (60.0, 30.0, 100, "between 0 and half the data rate (30 Hz)"),
    (60.0, 0.0, 100, "between 0"),
    (60.0, 6.0, 9, "9 samples are too few"),
])
def test_lowpass_refuses_what_it_cannot_filter(rate, cutoff, n, fragment):
    with pytest.raises(ValueError, match=r"lowpass_hz: .*" + fragment.replace("(", r"\(").replace(")", r"\)")):
        lowpass(np.zeros(n), rate, cutoff)


def test_the_inverse_dynamics_setup_says_its_cutoff(tmp_path):
    setup = tmp_path / "setup.xml"
    setup.write_text("<OpenSimDocument><InverseDynamicsTool>\n"
                     "<lowpass_cutoff_frequency_for_coordinates>  6.00000000 "
                     "</lowpass_cutoff_frequency_for_coordinates>\n</InverseDynamicsTool></OpenSimDocument>")
    assert id_coordinates_lowpass(setup) == 6.0
    setup.write_text(setup.read_text().replace("6.00000000", "-1"))
    assert id_coordinates_lowpass(setup) is None          # OpenSim's "no filtering"
    assert id_coordinates_lowpass(tmp_path / "absent.xml") is None
