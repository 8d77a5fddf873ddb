"""Figures of a signal taken a block at a time, in memory that does not grow with the log.

- `Quantiles`: percentiles from a histogram of logarithmic bins, each 0.1 % wide, of
  either sign, |v| from 1e-6 to 1e12 (a loop's times in µs): a percentile is the geometric
  centre of the bin of the sample of its rank, so within 0.05 % of a sample next to the
  exact (interpolated) percentile; the exact minimum and maximum are kept. A loop's
  compute time and lateness over a day's 86 million cycles take 83 k counters each.
- `MinMaxColumns`: a signal over a time span decimated for a plot of `columns` pixel
  columns: in each column its first, lowest, highest and last sample, in time order (the
  M4 aggregation of Jugel et al., VLDB 2014, that line charts of long series use: a line
  through these four points a column draws the same pixels as one through every sample).
  A day's plot is as big as a minute's.
"""
import math

import numpy as np

LOW = 1e-6
HIGH = 1e12
STEP = 1e-3
BINS = int(math.ceil(math.log(HIGH / LOW) / math.log1p(STEP))) + 1


class Quantiles:
    """Percentiles of values added in blocks (see the module). Each sign has its own bins
    of |v| from 1e-6 to 1e12 (a loop's times in µs: a picosecond to eleven days); a value
    nearer zero than 1e-6 counts in a bin of its own, read as 0; one beyond 1e12 in the
    last bin of its sign, read as the exact extreme. NaN is left out."""

    def __init__(self):
        # [negative bins, most negative first] [near zero] [positive bins]
        self.counts = np.zeros(2 * BINS + 1, dtype=np.int64)
        self.n = 0
        self.min = math.inf
        self.max = -math.inf

    def add(self, values):
        v = np.asarray(values, dtype=float)
        v = v[np.isfinite(v)]
        if not len(v):
            return
        self.n += len(v)
        self.min = min(self.min, float(v.min()))
        self.max = max(self.max, float(v.max()))
        mag = np.abs(v)
        big = mag >= LOW
        k = np.zeros(len(v), dtype=np.int64)
        bins = np.minimum((np.log(mag[big] / LOW) / math.log1p(STEP)).astype(np.int64),
                          BINS - 1)
        k[big] = np.where(v[big] > 0, BINS + 1 + bins, BINS - 1 - bins)
        k[~big] = BINS
        self.counts += np.bincount(k, minlength=2 * BINS + 1)

    def percentile(self, q):
        """The q-th percentile (0-100), NaN where nothing was added."""
        if not self.n:
            return math.nan
        if q <= 0:
            return self.min
        if q >= 100:
            return self.max
        rank = q / 100.0 * (self.n - 1)
        k = int(np.searchsorted(np.cumsum(self.counts), rank, side="right"))
        if k == BINS:
            value = 0.0
        elif k in (0, 2 * BINS):          # beyond the last bin: its extreme
            return self.min if k == 0 else self.max
        else:
            i = k - BINS - 1 if k > BINS else BINS - 1 - k
            value = LOW * math.exp((i + 0.5) * math.log1p(STEP))
            value = value if k > BINS else -value
        return min(max(value, self.min), self.max)


class MinMaxColumns:
    """A signal's M4 decimation over [t0, t1] into `columns` columns (see the module); add
    blocks of (t, v) in any order, then `points()`. Samples outside the span and NaN are
    left out."""

    def __init__(self, t0, t1, columns=2000):
        if not (math.isfinite(t0) and math.isfinite(t1)) or t1 < t0 or columns < 1:
            raise ValueError(f"no time span to decimate over ({t0} .. {t1}, {columns})")
        self.t0, self.t1, self.n = float(t0), float(t1), int(columns)
        self.samples = 0
        self.filled = np.zeros(self.n, dtype=bool)
        # (t, v) of each column's first, lowest, highest and last sample
        self.t = np.zeros((4, self.n))
        self.v = np.zeros((4, self.n))

    def add(self, t, v):
        t = np.asarray(t, dtype=float)
        v = np.asarray(v, dtype=float)
        ok = np.isfinite(v) & (t >= self.t0) & (t <= self.t1)
        t, v = t[ok], v[ok]
        if not len(t):
            return
        self.samples += len(t)
        width = self.t1 - self.t0
        col = np.zeros(len(t), dtype=np.int64) if width == 0 else \
            np.minimum(((t - self.t0) * (self.n / width)).astype(np.int64), self.n - 1)
        order = np.lexsort((t, col))
        col, t, v = col[order], t[order], v[order]
        starts = np.flatnonzero(np.r_[True, col[1:] != col[:-1]])
        ends = np.r_[starts[1:], len(col)] - 1
        seg = np.repeat(np.arange(len(starts)), np.diff(np.r_[starts, len(col)]))
        picks = [starts, self._first_where(v == np.minimum.reduceat(v, starts)[seg], seg),
                 self._first_where(v == np.maximum.reduceat(v, starts)[seg], seg), ends]
        cols = col[starts]
        new = ~self.filled[cols]
        for kind, i in enumerate(picks):
            tt, vv = t[i], v[i]
            if kind == 0:
                take = new | (tt < self.t[0, cols])
            elif kind == 1:
                take = new | (vv < self.v[1, cols])
            elif kind == 2:
                take = new | (vv > self.v[2, cols])
            else:
                take = new | (tt >= self.t[3, cols])
            self.t[kind, cols[take]] = tt[take]
            self.v[kind, cols[take]] = vv[take]
        self.filled[cols] = True

    @staticmethod
    def _first_where(mask, seg):
        idx = np.flatnonzero(mask)
        _, first = np.unique(seg[idx], return_index=True)
        return idx[first]

    def points(self):
        """(t, v) arrays: each filled column's four samples in time order, a sample that is
        two of them (a column of one sample) once."""
        cols = np.flatnonzero(self.filled)
        t = self.t[:, cols].T.reshape(-1)
        v = self.v[:, cols].T.reshape(-1)
        key = np.repeat(cols, 4)
        order = np.lexsort((t, key))
        t, v = t[order], v[order]
        keep = np.r_[True, (t[1:] != t[:-1]) | (v[1:] != v[:-1])]
        return t[keep], v[keep]
