"""Closed-loop subspace identification of the dynamic matrix (clid_ros.core.clsubspace, seed
004_58c3dc5b85f23eba.txt §3–4): exact on noise-free closed loops (SISO and 2×2) against the
true Markov parameters ``C A^{k−1} B`` of the simulated plant, the Hankel views against an
explicit construction, the noise case within a stated band of standard errors, one-line errors
on bad input, and a hypothesis property on random shapes."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from clid_ros.core.clsubspace import (
    block_hankel,
    dynamic_matrix,
    identify_cl_subspace,
    min_samples,
    rows_from_settling,
)
from clid_ros.core.errors import DataError, ParameterError


def rbs(n: int, m: int, rng: np.random.Generator, hold: int = 4) -> np.ndarray:
    """A random binary setpoint (±1) held ``hold`` samples, ``(n, m)``."""
    v = np.sign(rng.standard_normal((n // hold + 1, m)))
    return np.repeat(v, hold, axis=0)[:n]


def closed_loop(A, B, C, K, kp, ki, n, sigma=0.0, seed=0):  # type: ignore[no-untyped-def]
    """``x⁺ = A x + B u + K e``, ``y = C x + e`` under the diagonal discrete PI
    ``u(t) = u(t−1) + kp (ε(t) − ε(t−1)) + ki ε(t)``, ``ε = r − y``; returns r, u, y (2-D)."""
    A, B, C, K = (np.atleast_2d(np.asarray(a, dtype=float)) for a in (A, B, C, K))
    rng = np.random.default_rng(seed)
    m, l = C.shape[0], B.shape[1]
    r = rbs(n, m, rng)
    e = sigma * rng.standard_normal((n, m))
    x = np.zeros(A.shape[0])
    u = np.zeros((n, l))
    y = np.zeros((n, m))
    up = np.zeros(l)
    errp = np.zeros(m)
    for t in range(n):
        y[t] = C @ x + e[t]
        err = r[t] - y[t]
        u[t] = up + kp * (err - errp) + ki * err
        x = A @ x + B @ u[t] + K @ e[t]
        up, errp = u[t], err
    return r, u, y


def markov(A, B, C, k):  # type: ignore[no-untyped-def]
    """``g_1 … g_k`` = ``C A^{n−1} B``, ``(k, m, l)``."""
    A, B, C = (np.atleast_2d(np.asarray(a, dtype=float)) for a in (A, B, C))
    out = []
    P = np.eye(A.shape[0])
    for _ in range(k):
        out.append(C @ P @ B)
        P = A @ P
    return np.array(out)


SISO = {"A": [[1.5, -0.7], [1.0, 0.0]], "B": [[1.0], [0.0]], "C": [[1.0, 0.5]],
        "K": [[0.6], [0.2]]}  # fmt: skip
MIMO = {"A": np.diag([0.8, 0.7]), "B": [[0.5, 0.2], [0.1, 0.4]], "C": np.eye(2),
        "K": [[0.3, 0.0], [0.1, 0.2]]}  # fmt: skip


def test_feedthrough_plant_in_an_algebraic_loop():
    """``y = C x + D u + e`` with ``D = −0.5`` under the PI (direct term: an algebraic loop,
    solved per sample, as seed 004 §5.1's plant with ``D = −0.7759``): ``g_0 = D`` is
    ``feedthrough`` and ``g_1 … g_30`` the Markov parameters, to 1e-6."""
    A, B, C = (np.asarray(SISO[k], dtype=float) for k in ("A", "B", "C"))
    D, kp, ki, n = -0.5, 0.08, 0.03, 3000
    r = rbs(n, 1, np.random.default_rng(5))[:, 0]
    x, u, y, up, errp = np.zeros(2), np.zeros(n), np.zeros(n), 0.0, 0.0
    for t in range(n):
        y[t] = (float(C[0] @ x) + D * (up - kp * errp + (kp + ki) * r[t])) / (1 + D * (kp + ki))
        err = r[t] - y[t]
        u[t] = up + kp * (err - errp) + ki * err
        x = A @ x + B[:, 0] * u[t]
        up, errp = u[t], err
    res = identify_cl_subspace(r, u, y, rows=30)
    np.testing.assert_allclose(res.feedthrough, [[D]], atol=1e-6)
    np.testing.assert_allclose(res.impulse, markov(A, B, C, 30), atol=1e-6, rtol=0)
    np.testing.assert_allclose(res.step[0, 0, 0], D + 1.0, atol=1e-6)  # s_1 = g_0 + g_1


def test_hankel_views_equal_explicit_construction():
    rng = np.random.default_rng(1)
    x = rng.standard_normal((40, 3))
    H = block_hankel(x, 4, 20, start=5)
    explicit = np.array([[x[5 + k + c, a] for c in range(20)] for k in range(4) for a in range(3)])
    np.testing.assert_array_equal(H, explicit)
    assert np.shares_memory(H, x) and not H.flags.writeable  # a view, no copy
    np.testing.assert_array_equal(block_hankel(x[:, 0], 3, 5), [[x[k + c, 0] for c in range(5)]
                                                               for k in range(3)])  # fmt: skip


def test_siso_noise_free_equals_true_impulse():
    r, u, y = closed_loop(**SISO, kp=0.08, ki=0.03, n=3000)
    res = identify_cl_subspace(r[:, 0], u[:, 0], y[:, 0], rows=30)
    g = markov(SISO["A"], SISO["B"], SISO["C"], 30)
    np.testing.assert_allclose(res.impulse, g, atol=1e-6, rtol=0)
    np.testing.assert_allclose(res.feedthrough, 0.0, atol=1e-6)
    np.testing.assert_allclose(res.step, np.cumsum(g, axis=0), atol=1e-6, rtol=0)
    assert res.impulse.shape == (30, 1, 1) and res.dynamic_matrix.shape == (30, 30)
    assert res.cols == 3000 - 2 * 31 + 1
    assert any("noise-free" in w for w in res.warnings)  # noise model undetermined
    assert np.all(np.isnan(res.noise_impulse))


def test_mimo_noise_free_equals_true_markov_parameters():
    kp, ki = np.array([0.3, 0.4]), np.array([0.1, 0.12])
    r, u, y = closed_loop(**MIMO, kp=kp, ki=ki, n=2500)
    res = identify_cl_subspace(r, u, y, rows=25)
    g = markov(MIMO["A"], MIMO["B"], MIMO["C"], 25)
    np.testing.assert_allclose(res.impulse, g, atol=1e-6, rtol=0)
    assert res.dynamic_matrix.shape == (50, 50)
    d = res.as_dict()
    assert set(d["impulse"]) == {"y1/u1", "y1/u2", "y2/u1", "y2/u2"}
    np.testing.assert_allclose(d["impulse"]["y2/u1"], g[:, 1, 0], atol=1e-6)


def test_noise_within_four_standard_errors():
    """With innovation noise σ = 0.1 (seed 004 §5.1's level), the first 15 impulse coefficients
    and the first 8 noise-model coefficients lie within 4 of their standard errors of the true
    ones (the band's calibration against a Monte-Carlo spread: benchmarks/
    clsubspace_calibration.py)."""
    r, u, y = closed_loop(**SISO, kp=0.08, ki=0.03, n=6000, sigma=0.1, seed=3)
    res = identify_cl_subspace(r, u, y, rows=30)
    g = markov(SISO["A"], SISO["B"], SISO["C"], 15)[:, 0, 0]
    z = (res.impulse[:15, 0, 0] - g) / res.impulse_std[:15, 0, 0]
    assert np.all(np.abs(z) < 4), z
    A, K, C = (np.asarray(SISO[k]) for k in ("A", "K", "C"))
    lk = np.array([1.0] + [(C @ np.linalg.matrix_power(A, k - 1) @ K).item() for k in range(1, 8)])
    zl = (res.noise_impulse[1:8, 0, 0] - lk[1:]) / res.noise_std[1:8, 0, 0]
    assert res.noise_impulse[0, 0, 0] == 1.0
    assert np.all(np.abs(zl) < 4), zl
    assert np.all(res.impulse_std[:15] > 0) and np.all(np.isfinite(res.step_std))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_std_positive_on_a_noisy_short_tank_record(seed):  # type: ignore[no-untyped-def]
    """A short seed004-tank record (rows 60, cols 400: 1.6 Hankel columns per regressor, as
    short as the seed's §6 i = 200, j = 1500): every standard error is finite and > 0 (on main
    the truncated-kernel HAC sums were negative and clipped to 0 for 5–37 of the 60 impulse
    coefficients of these seeds), except ``l_0``'s, exactly 0 (``l_0 = I`` by definition)."""
    from clid_ros.core import mimo

    lp = mimo.seed004_tank(seed, rows=60, cols=400, samples=2 * 60 + 400 + 1)
    res = identify_cl_subspace(lp.r, lp.u, lp.y, rows=60, cols=400)
    for sd in (res.impulse_std, res.step_std, res.feedthrough_std, res.noise_std[1:]):
        assert np.all(np.isfinite(sd)) and np.all(sd > 0), sd
    assert np.all(res.noise_std[0] == 0.0)


@pytest.mark.parametrize(("k", "j", "lags", "scaled"),
                         [(3, 50, 4, False), (2, 200, 31, True), (2, 10, 7, True)])  # fmt: skip
def test_hac_std_is_the_bartlett_double_sum(k, j, lags, scaled):  # type: ignore[no-untyped-def]
    """``_hac_std`` (moving sums) equals the explicit ``sqrt(Σ_{c,c'} ψ_c ψ_c' w(c − c'))`` with
    the Bartlett weights ``w(τ) = max(0, 1 − |τ|/(2 lags))`` (also when the window is longer
    than the record), to 1e-12 relative."""
    from clid_ros.core.clsubspace import HAC_WINDOW, _hac_std

    rng = np.random.default_rng(j)
    psi, scale = rng.standard_normal((k, j)), rng.standard_normal(j)
    tau = np.abs(np.subtract.outer(np.arange(j), np.arange(j)))
    w = np.clip(1.0 - tau / (HAC_WINDOW * lags), 0.0, None)
    p = psi * scale if scaled else psi
    ref = np.sqrt(np.einsum("kc,cd,kd->k", p, w, p))
    got = _hac_std(psi, lags, scale if scaled else None)
    np.testing.assert_allclose(got, ref, rtol=1e-12)


def test_dynamic_matrix_is_dmc_layout():
    s = np.array([0.5, 1.2, 1.7])
    G = dynamic_matrix(s)
    np.testing.assert_array_equal(G, [[0.5, 0, 0], [1.2, 0.5, 0], [1.7, 1.2, 0.5]])


def _loop(n: int = 400) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    r, u, y = closed_loop(**SISO, kp=0.08, ki=0.03, n=n, sigma=0.05)
    return r[:, 0], u[:, 0], y[:, 0]


@pytest.mark.parametrize(
    ("change", "error", "text"),
    [
        (lambda r, u, y: (r, u, np.where(np.arange(y.size) == 7, np.nan, y)), DataError,
         "y: not finite"),
        (lambda r, u, y: (r, u[:-1], y), DataError, "r, u, y: lengths differ"),
        (lambda r, u, y: (np.ones_like(r), u, y), DataError, "r: column 1 is constant"),
        (lambda r, u, y: (r[:40], u[:40], y[:40]), DataError, "too short for rows=5"),
        (lambda r, u, y: (r, np.c_[u, u], y), ParameterError, "u: 2 input(s) for 1 output(s)"),
        (lambda r, u, y: (r[:, None, None], u, y), ParameterError, "r: expected a 1-D"),
    ],
)  # fmt: skip
def test_bad_data_is_a_one_line_error(change, error, text):  # type: ignore[no-untyped-def]
    r, u, y = change(*_loop())
    with pytest.raises(error) as info:
        identify_cl_subspace(r, u, y, rows=5)
    assert text in str(info.value) and "\n" not in str(info.value)


BAD_PARAMETERS = [
    ({"rows": 0}, "rows: must be an integer >= 1"),
    ({"rows": 2.5}, "rows: must be"),
    ({"rows": 5, "cols": 0}, "cols: must be"),
    ({"rows": 5, "cols": 390}, "cols: 390 columns"),
    ({"rows": 5, "cols": 20}, "cols: 20 Hankel columns"),
]


@pytest.mark.parametrize(("kw", "text"), BAD_PARAMETERS)
def test_bad_parameters_are_one_line_errors(kw, text):  # type: ignore[no-untyped-def]
    with pytest.raises((ParameterError, DataError)) as info:
        identify_cl_subspace(*_loop(), **kw)
    assert text in str(info.value)


def test_short_data_warns_and_strictly_proper_controller_is_rank_deficient():
    r, u, y = _loop(min_samples(8) + 10)
    res = identify_cl_subspace(r, u, y, rows=8)
    assert any("data too short for rows=8" in w for w in res.warnings)
    # a controller without a direct term (u(t) from y(t−1)): L^I_c singular, §4.1 (c)
    rng = np.random.default_rng(0)
    n = 600
    r2 = rbs(n, 1, rng)[:, 0]
    y2 = np.zeros(n)
    u2 = np.zeros(n)
    for t in range(1, n):
        y2[t] = 0.8 * y2[t - 1] + 0.5 * u2[t - 1] + 0.05 * rng.standard_normal()
        u2[t] = 0.3 * (r2[t - 1] - y2[t - 1])
    with pytest.raises(DataError, match="rank deficient"):
        identify_cl_subspace(r2, u2, y2, rows=5)


def test_rows_from_settling():
    assert rows_from_settling(25) == 30
    assert rows_from_settling(1) == 5
    with pytest.raises(ParameterError, match="settling_samples"):
        rows_from_settling(0)


def test_auto_rows_covers_the_settling_time():
    """§4.1 (a) default: the rows chosen hold every significant coefficient (1.2 × the last),
    and the true impulse response has decayed below 5 % of its peak by then."""
    from clid_ros.core.clsubspace import SETTLE_FRACTION, auto_rows

    r, u, y = closed_loop(**SISO, kp=0.08, ki=0.03, n=6000, sigma=0.1, seed=4)
    rows, how = auto_rows(r, u, y)
    g = markov(SISO["A"], SISO["B"], SISO["C"], 200)[:, 0, 0]
    assert "§4.1 (a)" in how and 10 <= rows <= 80
    assert np.all(np.abs(g[rows:]) < 2 * SETTLE_FRACTION * np.max(np.abs(g)))
    with pytest.raises(DataError, match="too few to choose rows"):
        auto_rows(r[:200], u[:200], y[:200])


@pytest.mark.property
@given(
    m=st.integers(1, 2), rows=st.integers(1, 6), extra=st.integers(0, 300),
    a=st.floats(0.0, 0.9), b=st.floats(0.1, 1.0), seed=st.integers(0, 2**16),
)  # fmt: skip
def test_property_random_shapes(m, rows, extra, a, b, seed):  # type: ignore[no-untyped-def]
    """Random sizes of a stable first-order loop (gain k = 0.3/b, |a − b k| < 1): the result has
    the documented shapes and relations (``s = cumsum(g)``, the dynamic matrix of ``s``, the
    Hankel view equal to its definition) or is a one-line DataError."""
    n = min_samples(rows, m, m) + extra
    A = a * np.eye(m)
    B = b * (np.eye(m) + 0.1 * (1 - np.eye(m)))
    r, u, y = closed_loop(A, B, np.eye(m), 0.2 * np.eye(m), kp=0.3 / b, ki=0.05 / b, n=n,
                          sigma=0.05, seed=seed)  # fmt: skip
    if m == 1:
        r, u, y = r[:, 0], u[:, 0], y[:, 0]
    try:
        res = identify_cl_subspace(r, u, y, rows=rows)
    except DataError as exc:
        assert "\n" not in str(exc)
        return
    assert res.impulse.shape == res.impulse_std.shape == res.step.shape == (rows, m, m)
    assert res.noise_impulse.shape == res.noise_std.shape == (rows, m, m)
    assert res.dynamic_matrix.shape == (rows * m, rows * m)
    np.testing.assert_allclose(res.step, res.feedthrough + np.cumsum(res.impulse, axis=0),
                               rtol=1e-12, atol=1e-12)  # fmt: skip
    np.testing.assert_array_equal(res.dynamic_matrix, dynamic_matrix(res.step))
    for sd in (res.impulse_std, res.step_std, res.noise_std[1:]):  # noisy data: never 0
        assert np.all(np.isfinite(sd)) and np.all(sd > 0)
    H = block_hankel(np.asarray(y).reshape(n, m), rows + 1, res.cols, rows + 1)
    assert H[m * rows, res.cols - 1] == np.asarray(y).reshape(n, m)[2 * rows + res.cols, 0]


# -- clid identify --algorithm cl-subspace -----------------------------------------------------


def _run(capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, str, str]:
    from clid_ros.cli import main as clid_main

    try:
        rc = clid_main(["identify", *args])
    except SystemExit as exc:  # argparse usage errors
        rc = int(exc.code or 0)
    out, err = capsys.readouterr()
    return rc, out, err


def test_cli_siso_json_equals_true_impulse_and_notes_the_controller(tmp_path, capsys):  # type: ignore[no-untyped-def]
    import json

    from clid_ros.core.closedloop import LoopData
    from clid_ros.io.csvio import write_csv

    r, u, y = closed_loop(**SISO, kp=0.08, ki=0.03, n=2000)
    p = tmp_path / "siso.csv"  # the SISO layout t,r,u,y
    write_csv(p, LoopData(t=np.arange(2000.0), r=r[:, 0], u=u[:, 0], y=y[:, 0]))
    rc, out, err = _run(capsys, str(p), "--algorithm", "cl-subspace", "--rows", "30", "--json",
                        "--R", "1", "--S", "1")  # fmt: skip
    assert rc == 0, err
    d = json.loads(out)
    g = markov(SISO["A"], SISO["B"], SISO["C"], 30)[:, 0, 0]
    np.testing.assert_allclose(d["impulse"], g, atol=1e-6)
    np.testing.assert_allclose(d["step"], np.cumsum(g), atol=1e-6)
    assert len(d["dynamic_matrix"]) == 30 and d["dynamic_matrix"][1][:2] == d["step"][1::-1]
    assert d["rows"] == 30 and d["cols"] == 2000 - 61
    assert set(d["std"]) >= {"impulse", "step", "noise_impulse"}
    assert "ignored" in d["notes"][0]
    assert d["noise_impulse"][0] is None  # noise-free: undetermined (NaN → null)
    rc, out, _ = _run(capsys, str(p), "--algorithm", "cl-subspace", "--rows", "30")
    assert rc == 0 and "g_k" in out and "s_k" in out


def test_cli_mimo_csv_keys_and_validation(tmp_path, capsys):  # type: ignore[no-untyped-def]
    import json

    from clid_ros.io.csvio import write_mimo_csv

    kp, ki = np.array([0.3, 0.4]), np.array([0.1, 0.12])
    r, u, y = closed_loop(**MIMO, kp=kp, ki=ki, n=3000, sigma=0.1, seed=2)
    p = tmp_path / "mimo.csv"
    write_mimo_csv(p, np.arange(3000.0), r, u, y)
    rc, out, err = _run(capsys, str(p), "--algorithm", "cl-subspace", "--rows", "20", "--json")
    assert rc == 0, err
    d = json.loads(out)
    assert set(d["impulse"]) == {"y1/u1", "y1/u2", "y2/u1", "y2/u2"}
    assert set(d["noise_impulse"]) == {"y1/e1", "y1/e2", "y2/e1", "y2/e2"}
    assert len(d["dynamic_matrix"]) == 40 and len(d["dynamic_matrix"][0]) == 40
    w = d["validation"]["whiteness"]
    assert w["passed"] and set(w["rn_max"]) == {"e1", "e2"}  # a right model: white noise
    assert set(d["validation"]["fit"]["fit_percent"]) == {"y1", "y2"}


@pytest.mark.parametrize(
    ("args", "text"),
    [
        (["--rows", "0"], "--rows"),
        (["--rows", "400"], "too short for rows=400"),
        (["--rows", "5", "--sweep", "na=1:2"], "--sweep is not for --algorithm cl-subspace"),
    ],
)
def test_cli_errors_are_one_line(tmp_path, capsys, args, text):  # type: ignore[no-untyped-def]
    from clid_ros.io.csvio import write_mimo_csv

    r, u, y = closed_loop(**SISO, kp=0.08, ki=0.03, n=500, sigma=0.1)
    p = tmp_path / "x.csv"
    write_mimo_csv(p, np.arange(500.0), r, u, y)
    rc, _, err = _run(capsys, str(p), "--algorithm", "cl-subspace", *args)
    assert rc == 2 and text in err and err.count("\n") == 1 and "Traceback" not in err


SIMUBF_BAG = str(Path(__file__).resolve().parents[1] / "bags" / "simubf.mcap")


def test_cli_rows_only_for_cl_subspace(capsys):  # type: ignore[no-untyped-def]
    rc, _, err = _run(capsys, SIMUBF_BAG, "--algorithm", "arx", "--rows", "5")
    assert rc == 2 and "--rows and --cols are for --algorithm cl-subspace" in err


def test_cli_siso_mcap_ignores_the_recorded_controller(capsys):  # type: ignore[no-untyped-def]
    import json

    rc, out, err = _run(capsys, SIMUBF_BAG, "--algorithm", "cl-subspace", "--rows", "10",
                        "--json")  # fmt: skip
    assert rc == 0, err
    d = json.loads(out)
    assert len(d["impulse"]) == 10 and "recorded" in d["notes"][0] and d["recording"]


def test_core_module_does_not_import_rclpy():
    import subprocess
    import sys

    code = (
        "import sys, clid_ros.core.clsubspace, clid_ros.io.csvio; "
        "assert 'rclpy' not in sys.modules, sorted(m for m in sys.modules if 'rclpy' in m)"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
