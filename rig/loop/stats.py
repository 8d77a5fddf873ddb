"""Bounded-memory latency statistics for runs of any length."""
import numpy as np


class Histogram:
    """Counts of values in fixed bins (default 1 us up to 100 ms, overflow in the last bin):
    exact to the bin width for percentiles, constant memory however long the run."""

    def __init__(self, bin_s=1e-6, max_s=0.1):
        self.bin_s = bin_s
        self.counts = np.zeros(int(round(max_s / bin_s)) + 1, dtype=np.int64)
        self.n = 0
        self.max = float("-inf")
        self._last = len(self.counts) - 1

    def add(self, value_s):
        i = int(value_s / self.bin_s)
        if i < 0:
            i = 0
        elif i > self._last:
            i = self._last
        self.counts[i] += 1
        self.n += 1
        if value_s > self.max:
            self.max = value_s

    def percentile(self, q):
        if self.n == 0:
            return float("nan")
        c = np.cumsum(self.counts)
        i = int(np.searchsorted(c, q / 100.0 * self.n))
        return (i + 0.5) * self.bin_s
