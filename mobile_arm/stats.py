"""Timing statistics in one place: the median and p99 every run summary reports, over a list or
streamed in bounded memory (an 8-hour run keeps its summary without keeping every tick)."""

from __future__ import annotations

import math
from collections.abc import Iterable

import numpy as np

#: Relative width of a histogram bin once `Quantiles` stops keeping every value: its median
#: and p99 are then within this fraction of the exact ones.
RESOLUTION = 0.005


def median_p99(values: Iterable[float]) -> dict[str, float | None]:
    """{median, p99} of `values`, rounded to 1e-4; None for both when there are none."""
    a = np.asarray(list(values), dtype=float)
    a = a[np.isfinite(a)]
    if len(a) == 0:
        return {"median": None, "p99": None}
    return {"median": round(float(np.median(a)), 4), "p99": round(float(np.percentile(a, 99)), 4)}


class Quantiles:
    """A stream of non-negative values (e.g. ms) in bounded memory: the exact values up to
    `capacity`, then a histogram of log-spaced bins of relative width RESOLUTION (values below
    `floor` share the first bin). `total` and `max` are exact."""

    def __init__(self, capacity: int = 4096, floor: float = 1e-6) -> None:
        self.capacity, self.floor = capacity, floor
        self.count = 0
        self.total = 0.0
        self.max: float | None = None
        self._values: list[float] | None = []
        self._bins: dict[int, int] = {}

    def add(self, value: float) -> None:
        if not math.isfinite(value):
            return
        self.count += 1
        self.total += value
        self.max = value if self.max is None else max(self.max, value)
        if self._values is not None:
            self._values.append(value)
            if len(self._values) > self.capacity:
                for v in self._values:
                    self._bin(v)
                self._values = None
        else:
            self._bin(value)

    def _bin(self, value: float) -> None:
        i = max(0, math.floor(math.log(max(value, self.floor) / self.floor)
                              / math.log1p(RESOLUTION)))
        self._bins[i] = self._bins.get(i, 0) + 1

    @property
    def mean(self) -> float | None:
        """The exact mean, None when empty."""
        return self.total / self.count if self.count else None

    def quantile(self, q: float) -> float | None:
        """The q-quantile (0 ≤ q ≤ 1), None when empty."""
        if self.count == 0:
            return None
        if self._values is not None:
            return float(np.quantile(self._values, q))
        rank, seen = q * (self.count - 1), 0
        for i in sorted(self._bins):
            seen += self._bins[i]
            if seen > rank:
                return self.floor * (1 + RESOLUTION) ** (i + 0.5)
        return self.floor * (1 + RESOLUTION) ** (max(self._bins) + 0.5)

    def summary(self) -> dict[str, float | None]:
        """{median, p99} rounded to 1e-4 (None when empty), as `median_p99`."""
        med, p99 = self.quantile(0.5), self.quantile(0.99)
        return {"median": None if med is None else round(med, 4),
                "p99": None if p99 is None else round(p99, 4)}


__all__ = ["RESOLUTION", "Quantiles", "median_p99"]
