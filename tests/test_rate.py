"""The rate statistics of ``fleet topic hz`` (fleet.net.topics.rate_stats), from known arrival times."""

from __future__ import annotations

import pytest

from fleet.net import topics


def test_rate_stats_of_known_arrivals():
    stats = topics.rate_stats([0.0, 0.05, 0.10, 0.20, 0.25])  # periods 0.05, 0.05, 0.10, 0.05
    assert stats.window == 4
    assert stats.rate_hz == pytest.approx(4 / 0.25)
    assert (stats.min_period_s, stats.max_period_s) == (pytest.approx(0.05), pytest.approx(0.10))
    assert topics.rate_stats([1.0]) is None
