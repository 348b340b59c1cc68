"""Is the excitation persistently exciting of the order the model needs?

A signal ``x`` is persistently exciting of order ``n`` when its ``n × n`` autocovariance matrix
``Γ_n = [c(i − j)]``, ``c(k) = (1/N) Σ x̃(t) x̃(t − k)`` with ``x̃ = x − mean(x)``, has full rank
(Gevers / Ljung condition as stated in 000_fd42851cc57276d6.txt, "Consistent prediction-error
estimation", item 2: "the autocovariance matrix Γ_u ... must be of full rank for dimensions
corresponding to the order of the models"; Landau, 001_d05c7d16d2c69aac.txt: "To have in
addition « parameter convergence » you need a persistent excitation (i.e.: rich input like
P.R.B.S.)"). A closed-loop output-error estimator of ``na + nb`` plant parameters needs the
external excitation (``r``, or ``x`` added to the actuator) persistently exciting of order
``na + nb``: a constant setpoint is of order 0, a single sinusoid of order 2, a PRBS of a high
order.

The rank is numerical: ``Γ_n`` is symmetric positive semi-definite, and its order is the number
of eigenvalues above :data:`RANK_TOL` times the largest (finite records of a sinusoid leave an
eigenvalue of relative size ``O(1/N)``, well below it). At most :data:`WINDOW` samples (the last
ones) are used, so the cost is bounded: ``O(WINDOW · n)``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

#: relative eigenvalue threshold of the numerical rank
RANK_TOL = 1e-3
#: samples the test looks at (the last ones)
WINDOW = 20_000


def excitation_order(x: ArrayLike, order: int) -> int:
    """The largest ``k ≤ order`` for which ``x`` is persistently exciting of order ``k`` (the
    numerical rank of ``Γ_order``; see the module docstring). Non-finite samples are taken as
    the mean (a missing sample carries no excitation); fewer than ``order + 1`` finite samples,
    or a constant signal, give 0.

    >>> excitation_order(np.ones(100), 4)
    0
    >>> excitation_order(np.sin(0.3 * np.arange(2000)), 4)
    2
    """
    xs = np.asarray(x, dtype=float)[-WINDOW:]
    finite = np.isfinite(xs)
    n_ok = int(np.count_nonzero(finite))
    if order < 1 or n_ok <= order:
        return 0
    xt = np.where(finite, xs - xs[finite].mean(), 0.0)
    scale = float(np.max(np.abs(xt)))
    if not np.isfinite(scale) or scale == 0.0:
        return 0
    xt = xt / scale  # no overflow in the products below
    n = xt.size
    c = np.array([float(np.dot(xt[k:], xt[: n - k])) / n for k in range(order)])
    gamma = c[np.abs(np.subtract.outer(np.arange(order), np.arange(order)))]
    eig = np.linalg.eigvalsh(gamma)
    top = float(eig[-1])
    if not top > 0.0:
        return 0
    return int(np.count_nonzero(eig > RANK_TOL * top))
