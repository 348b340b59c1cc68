"""Spectra of ITCLI's frequency-domain panels (Rivera, 000_fd42851cc57276d6.txt, "ITCLI": "Power
Spectrum: plots the power spectrum of the input signal and residuals", "Additive Error: shows the
additive error and sensitivity function over frequency").

* Power spectral density by Welch's method (``scipy.signal.welch``): Hann window of
  :data:`WELCH_SEGMENT` samples (the whole record when shorter), 50 % overlap, each segment's mean
  removed, averaged periodograms. The density is the two-sided one of the seed's notation,
  ``Φx(ω) = Σ_k Rx(k) e^{-jωk}``, so that ``var x = (1/2π) ∫_{-π}^{π} Φx(ω) dω`` and a white
  sequence of variance σ² has ``Φ ≡ σ²`` (000_fd42851cc57276d6.txt, "Accuracy": ``Φv = |H|² σa²``).
  It is given for ``ω ∈ [0, π]`` rad/sample (``Hz = ω / (2π T)``). With ``K`` segments each bin
  is a mean of ``K`` periodograms: relative standard deviation ``√((1 + 2c²)/K)``, ``c = 0.167``
  the correlation of Hann segments at 50 % overlap (Harris 1978), except at ω = 0 (mean removed)
  and ω = π.
* Additive error ``|p(e^{jω}) − p̂(e^{jω})|`` of a model ``p̂ = B̂/Â`` against the plant ``p = B/A``.
* The frequency weighting of that error in closed-loop output-error identification (Landau,
  001_d05c7d16d2c69aac.txt, "Properties of the Estimated Model (1)" and "(2)"): CLOE minimises
  ``∫ |Syp|² |G − Ĝ|² |Ŝyp|² Φru dω`` (excitation at the plant input) and
  ``∫ |Syp|² |G − Ĝ|² |Ŝup|² Φr dω`` (at the reference, ``T = R``). For any ``T`` the
  noise-free residual is ``ε = T S (B Â − B̂ A) / (P P̂) r = Syp (Â T / P̂) (G − Ĝ) r``, so the
  weight is :func:`cloe_error_weight` ``|Syp| |Â T / P̂|`` (``T = S`` for actuator injection
  gives the first case, ``T = R`` the second): the model must be right where the sensitivity is
  large.
* The model's own uncertainty ``Cov p̂(e^{jω}) ≈ J Σθ Jᴴ`` (first order in θ̂;
  000_fd42851cc57276d6.txt, "Variance Considerations - Direct Approach": ``Cov p̃(e^{jω})``), the
  only error measure when the true plant is unknown; it shows variance, not bias.

Frequency responses are those of :meth:`clid_ros.core.poly.TransferFunction.freqresp` and the
sensitivity functions those of :func:`clid_ros.core.poly.sensitivities` (the ones the design's
modulus margin, :func:`clid_ros.core.design.margins`, uses).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import DataError
from .poly import RST, TransferFunction, char_poly, pmul, sensitivities

FloatArray = NDArray[np.float64]
ComplexArray = NDArray[np.complex128]

#: Welch segment length (samples) and window; 50 % overlap
WELCH_SEGMENT = 256
WELCH_WINDOW = "hann"
#: fewer samples than this: no spectrum (said in :attr:`Spectrum.note`)
MIN_SPECTRUM_SAMPLES = 16
#: correlation of two Hann-windowed periodograms at 50 % overlap (Harris 1978: 16.7 %)
HANN_OVERLAP_CORRELATION = 0.167


@dataclass(frozen=True)
class Spectrum:
    """``Φx(ω)`` on ``w`` (rad/sample, 0 … π); empty arrays and a ``note`` when not computable."""

    w: FloatArray
    density: FloatArray
    segment: int  # samples per Welch segment
    segments: int  # K, periodograms averaged
    samples: int
    note: str | None = None

    @property
    def relative_std(self) -> float:
        """Relative standard deviation of a bin (0 < ω < π): ``√((1 + 2c²)/K)``, ``c`` =
        :data:`HANN_OVERLAP_CORRELATION` (two neighbours overlap each segment)."""
        if not self.segments:
            return math.inf
        return math.sqrt((1.0 + 2.0 * HANN_OVERLAP_CORRELATION**2) / self.segments)


def hertz(w: ArrayLike, sample_time: float) -> FloatArray:
    """``ω`` [rad/sample] → Hz for the sample time ``T`` [s]: ``ω / (2π T)``."""
    return np.asarray(w, dtype=float) / (2.0 * math.pi * float(sample_time))


def power_spectrum(x: ArrayLike, segment: int = WELCH_SEGMENT, name: str = "x") -> Spectrum:
    """Welch estimate of ``Φx(ω)``, ω ∈ [0, π] (module docstring for the conventions).

    Raises :class:`DataError` naming ``name`` for non-finite samples; fewer than
    :data:`MIN_SPECTRUM_SAMPLES` samples give an empty spectrum with a note, and a constant
    ``x`` a zero one with a note.
    """
    from scipy.signal import welch

    v = np.asarray(x, dtype=float).ravel()
    if not np.all(np.isfinite(v)):
        raise DataError(f"{name}: the power spectrum needs finite samples")
    n = v.size
    if n < MIN_SPECTRUM_SAMPLES:
        empty = np.zeros(0)
        few = f"{name}: {n} samples, fewer than {MIN_SPECTRUM_SAMPLES}: no power spectrum"
        return Spectrum(empty, empty, 0, 0, n, few)
    seg = int(min(segment, n))
    step = seg - seg // 2
    f, p = welch(v, fs=1.0, window=WELCH_WINDOW, nperseg=seg, noverlap=seg // 2,
                 detrend="constant", return_onesided=False, scaling="density")  # fmt: skip
    keep = np.arange(seg // 2 + 1)  # 0 … 1/2 cycles/sample (index seg/2 is ±1/2)
    w = 2.0 * math.pi * np.abs(f[keep])
    dens = np.asarray(p[keep], dtype=float)
    note: str | None = None
    if np.ptp(v) == 0.0:  # the segments' mean removal leaves rounding at most: exactly zero
        dens = np.zeros_like(dens)
        note = f"{name} is constant over the {n} samples: zero power spectrum"
    return Spectrum(w, dens, seg, 1 + (n - seg) // step, n, note)


def plant_response(A: ArrayLike, B: ArrayLike, w: ArrayLike) -> ComplexArray:
    """``p(e^{jω}) = B(e^{-jω}) / A(e^{-jω})`` (``B`` the full numerator with its delay)."""
    return TransferFunction(np.asarray(B, dtype=float), np.asarray(A, dtype=float)).freqresp(w)


def additive_error(
    A: ArrayLike, B: ArrayLike, A_hat: ArrayLike, B_hat: ArrayLike, w: ArrayLike
) -> FloatArray:
    """``|p(e^{jω}) − p̂(e^{jω})|`` of the model ``B̂/Â`` against the plant ``B/A``."""
    return np.asarray(np.abs(plant_response(A, B, w) - plant_response(A_hat, B_hat, w)), float)


def output_sensitivity(A: ArrayLike, B: ArrayLike, ctrl: RST, w: ArrayLike) -> FloatArray:
    """``|Syp(e^{jω})| = |A S / P|``, ``P = A S + B R`` (:func:`~clid_ros.core.poly.sensitivities`;
    its maximum is the inverse of the modulus margin)."""
    return np.asarray(np.abs(sensitivities(A, B, ctrl)["Syp"].freqresp(w)), dtype=float)


def cloe_error_weight(
    A: ArrayLike, B: ArrayLike, A_hat: ArrayLike, B_hat: ArrayLike, ctrl: RST, w: ArrayLike
) -> FloatArray:
    """``|Syp| |Â T / P̂|``: the weight of ``|G − Ĝ|`` in the CLOE residual (module docstring;
    001_d05c7d16d2c69aac.txt, "Properties of the Estimated Model (1)/(2)"). ``Syp`` is the loop's
    with the plant ``B/A`` (the truth, or the model itself when the truth is unknown), ``ctrl``
    the controller as the predictor sees it (``T = S`` for actuator injection)."""
    P_hat = char_poly(A_hat, B_hat, ctrl)
    model_t = TransferFunction(pmul(np.asarray(A_hat, dtype=float), ctrl.T), P_hat)
    return output_sensitivity(A, B, ctrl, w) * np.abs(model_t.freqresp(w))


def response_jacobian(A_hat: ArrayLike, B_hat: ArrayLike, na: int, nb: int, d: int,
                      w: ArrayLike) -> ComplexArray:  # fmt: skip
    """``∂p̂(e^{jω})/∂θ`` for ``θ = [a1 … a_na, b1 … b_nb]``, ``p̂ = B̂/Â``:
    ``∂p̂/∂a_i = −p̂ e^{-jωi} / Â``, ``∂p̂/∂b_i = e^{-jω(d+i)} / Â``; shape (len(w), na + nb)."""
    ww = np.asarray(w, dtype=float)
    z1 = np.exp(-1j * ww)
    a = np.asarray(A_hat, dtype=float)
    den = np.polyval(a[::-1], z1)
    p = plant_response(a, B_hat, ww)
    cols = [-p * z1**i / den for i in range(1, na + 1)]
    cols += [z1 ** (d + i) / den for i in range(1, nb + 1)]
    return np.column_stack(cols) if cols else np.zeros((ww.size, 0), dtype=complex)


def response_std(A_hat: ArrayLike, B_hat: ArrayLike, na: int, nb: int, d: int,
                 covariance: ArrayLike, w: ArrayLike) -> FloatArray:  # fmt: skip
    """``σp̂(ω) = √(J Σθ Jᴴ)`` (:func:`response_jacobian`): the first-order standard deviation
    of the complex ``p̂(e^{jω})`` from the covariance ``Σθ`` of the plant parameters (the leading
    ``na + nb`` rows/columns are used); NaN where ``Σθ`` is not finite."""
    J = response_jacobian(A_hat, B_hat, na, nb, d, w)
    k = na + nb
    cov = np.asarray(covariance, dtype=float)[:k, :k]
    if not np.all(np.isfinite(cov)):
        return np.full(J.shape[0], math.nan)
    var = np.real(np.einsum("wi,ij,wj->w", J, cov, np.conj(J)))
    return np.sqrt(np.maximum(var, 0.0))
