"""Chunk-safe, one-sample-at-a-time linear filtering that matches ``scipy.signal.lfilter``.

``StreamFilter(b, a)`` realises ``a(q⁻¹) y = b(q⁻¹) x`` in direct form II transposed, the form
``scipy.signal.lfilter`` uses, so stepping it sample by sample and filtering the whole array at once
agree to rounding (tested). Strictly proper filters (``b[0] == 0``) expose their next output before
the current input is known (``peek``), which is what a sampled plant needs: ``y(t)`` depends on
``u(t-1), u(t-2), …`` only.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.signal import lfilter

from .errors import ModelError
from .poly import as_poly


class StreamFilter:
    """``y(t) = (b0 x(t) + z0(t)) / 1`` with ``a`` normalised so that ``a0 = 1``."""

    def __init__(self, b: ArrayLike, a: ArrayLike, *, name: str = "filter") -> None:
        bb = as_poly(b, f"{name} numerator")
        aa = as_poly(a, f"{name} denominator")
        if aa[0] == 0.0:
            raise ModelError(f"{name} denominator: leading coefficient must be non-zero")
        n = max(bb.size, aa.size)
        self.b = np.zeros(n)
        self.a = np.zeros(n)
        self.b[: bb.size] = bb / aa[0]
        self.a[: aa.size] = aa / aa[0]
        self.z = np.zeros(n - 1)

    @property
    def strictly_proper(self) -> bool:
        return self.b[0] == 0.0

    def peek(self) -> float:
        """Output at the current sample of a strictly proper filter (independent of x(t))."""
        if not self.strictly_proper:
            raise ModelError("peek() needs a strictly proper filter (b0 == 0)")
        return float(self.z[0]) if self.z.size else 0.0

    def step(self, x: float) -> float:
        """Filter one sample and return ``y(t)``."""
        z = self.z
        y = self.b[0] * x + (z[0] if z.size else 0.0)
        n = z.size
        for i in range(n - 1):
            z[i] = self.b[i + 1] * x + z[i + 1] - self.a[i + 1] * y
        if n:
            z[n - 1] = self.b[n] * x - self.a[n] * y
        return float(y)

    def run(self, x: ArrayLike) -> NDArray[np.float64]:
        """Filter a whole array from the current state (state is advanced), via lfilter."""
        xx = np.asarray(x, dtype=float)
        if self.z.size == 0:
            return self.b[0] * xx
        y, zf = lfilter(self.b, self.a, xx, zi=self.z)
        self.z = np.asarray(zf, dtype=float)
        return np.asarray(y, dtype=float)

    def reset(self) -> None:
        self.z[:] = 0.0
