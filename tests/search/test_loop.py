"""The generation loop: the population shares, and every role called through its protocol."""

from __future__ import annotations

import gprl
from gprl.search.loop import operator_counts


def test_operator_counts_follow_the_paper_ratios():
    assert operator_counts(1000, gprl.GPRL().rates()) == {
        "crossover": 450, "reproduction": 50, "cancellation": 100, "mutation": 100, "new_random": 300,
    }


def test_operator_counts_fill_small_populations_exactly():
    for size in range(1, 40):
        counts = operator_counts(size, gprl.GPRL().rates())
        assert sum(counts.values()) == size and counts["crossover"] % 2 == 0 and min(counts.values()) >= 0
