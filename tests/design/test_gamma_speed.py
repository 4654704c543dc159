"""Gamma(Omega) over the continuous speed range: a narrow peak between the 300 scan speeds is found."""
import numpy as np
import pytest

from twin.design.gamma import SPEEDS_RPM, golden_max, refine_maxima


def narrow(rpm):
    """A smooth background with a Lorentzian peak 4 rpm wide at 21,970.3 rpm (the crossing of the issue)."""
    return 0.76 + 0.004 * np.sin(rpm / 4000.0) + 0.3 / (1.0 + ((rpm - 21_970.3) / 2.0) ** 2)


def test_refinement_finds_a_narrow_peak_that_the_300_point_scan_misses():
    scan = narrow(SPEEDS_RPM)
    dense = np.linspace(21_800.0, 22_100.0, 300_001)        # 0.001 rpm spacing
    true_max = narrow(dense).max()
    assert scan.max() < 0.9 * true_max                        # the scan misses it
    found = refine_maxima(narrow, SPEEDS_RPM, scan)
    best = max(found, key=lambda p: p[1])
    assert best[1] == pytest.approx(true_max, rel=1e-3)
    assert best[0] == pytest.approx(21_970.3, abs=0.5)


def test_golden_section_finds_the_maximum_of_a_kink():
    """The max of two crossing lines (a mode crossing): a nonsmooth peak, found to the interval width."""
    f = lambda x: min(1.0 + 0.01 * (x - 100.0), 1.0 - 0.02 * (x - 100.0))
    x, v, n = golden_max(f, 0.0, 300.0, xtol=1e-3)
    assert x == pytest.approx(100.0, abs=2e-3) and v == pytest.approx(1.0, abs=1e-4)
    assert n < 40
