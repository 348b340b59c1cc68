"""Seed 004 §5.1 (004_58c3dc5b85f23eba.txt) noise-free: ``identify_cl_subspace`` on the
``seed004-siso`` scenario of ``clid_ros.core.mimo`` returns the true Markov parameters (the part 4
of ``benchmarks/seed004_reproduction.py`` on a short loop), and the index conventions between the
two modules: clsubspace's ``feedthrough`` is ``g_0 = D``, ``impulse[k−1]`` is ``g_k`` and
``step[k−1]`` is ``s_k`` of ``MimoPlant.impulse`` / ``MimoPlant.step``."""

from __future__ import annotations

import numpy as np

from clid_ros.core import mimo
from clid_ros.core.clsubspace import identify_cl_subspace

ROWS, COLS = 10, 200


def test_noise_free_siso_scenario_gives_the_true_coefficients() -> None:
    # clsubspace needs N >= 2 (i + 1) + j - 1: two samples more than mimo's default 2 i + j - 1
    loop = mimo.seed004_siso(0, rows=ROWS, cols=COLS, samples=2 * ROWS + COLS + 1, sigma=0.0)
    res = identify_cl_subspace(loop.r, loop.u, loop.y, ROWS, COLS)
    plant = mimo.seed004_siso_plant(sigma=0.0)
    g = plant.impulse(ROWS + 1)  # g_0 … g_i
    s = plant.step(ROWS + 1)
    assert abs(g[0, 0, 0] - (-0.7759)) < 1e-12  # D ≠ 0: the algebraic loop of §5.1
    assert np.max(np.abs(res.feedthrough - g[0])) <= 1e-6
    assert np.max(np.abs(res.impulse - g[1:])) <= 1e-6
    assert np.max(np.abs(res.step - s[1:])) <= 1e-6  # both: s_k = Σ_{n=0..k} g_n, g_0 included
    # loop.impulse holds g_0 … g_{rows−1}: the same numbers as the plant's
    assert np.array_equal(loop.impulse, g[:ROWS])
