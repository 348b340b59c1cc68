"""MIMO plants, the MIMO DMC and the seed 004 loops (clid_ros/core/mimo.py, issue 14).

References: closed forms (ZOH of ``K e^{-θs}/(τ s + 1)``, sampled continuous step responses,
``C A^{k-1} B``), the project's SISO DMC and PID, and the seed's numbers
(004_58c3dc5b85f23eba.txt §5.1, §5.2, §6).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from clid_ros.core import mimo
from clid_ros.core.clsubspace import dynamic_matrix
from clid_ros.core.controllers import DMC, PID
from clid_ros.core.dmcmatrices import dmc_matrices
from clid_ros.core.errors import ParameterError


def _step_run(plant: mimo.MimoPlant, u: np.ndarray) -> np.ndarray:
    plant.reset()
    y = np.zeros((u.shape[0], plant.n_outputs))
    for k in range(u.shape[0]):
        plant.free_output()
        y[k] = plant.advance(u[k])
    return y


# ---- ZOH of one element ----------------------------------------------------------------------


@pytest.mark.parametrize(("theta", "lag", "frac"), [(0.0, 0, 0.0), (4.0, 2, 0.0), (3.0, 1, 1.0),
                                                    (1.0, 0, 1.0), (7.0, 3, 1.0)])  # fmt: skip
def test_zoh_first_order_with_delay_closed_form(theta: float, lag: int, frac: float) -> None:
    K, tau, T = 12.8, 16.7, 2.0
    B, A = mimo.element_zoh(mimo.first_order(K, tau, theta), T)
    a = math.exp(-T / tau)
    np.testing.assert_allclose(A, [1.0, -a], rtol=0, atol=1e-14)
    if frac == 0.0:
        want = np.r_[np.zeros(lag + 1), K * (1 - a)]
    else:
        e = math.exp(-(T - frac) / tau)
        want = np.r_[np.zeros(lag + 1), K * (1 - e), K * (e - a)]
    np.testing.assert_allclose(B, want, rtol=1e-13, atol=1e-13)


def test_column_step_equals_sampled_continuous_step() -> None:
    """Under a ZOH a unit step is exact: s_k = K (1 − e^{-(kT−θ)/τ}) for kT > θ, else 0."""
    plant = mimo.seed004_column_plant(sigma=0.0)
    s = plant.step(60)
    t = 2.0 * np.arange(60)
    for i, row in enumerate(mimo.SEED004_COLUMN["G"]):
        for j, (K, tau, theta) in enumerate(row):
            want = np.where(t > theta, K * (1 - np.exp(-(t - theta) / tau)), 0.0)
            np.testing.assert_allclose(s[:, i, j], want, rtol=0, atol=1e-11)
    np.testing.assert_allclose(plant.dc_gain(), [[12.8, -18.9], [6.6, -19.4]], atol=1e-10)
    for i, ((K, tau, theta),) in enumerate(mimo.SEED004_COLUMN["H"]):
        sn = np.cumsum(plant.noise_impulse(60)[:, i, 0])
        np.testing.assert_allclose(sn, np.where(t > theta, K * (1 - np.exp(-(t - theta) / tau)),
                                                0.0), atol=1e-11)  # fmt: skip


# ---- block vs step -----------------------------------------------------------------------------


def test_column_block_equals_stepping() -> None:
    plant = mimo.seed004_column_plant(sigma=0.3, seed=4)
    u = np.random.default_rng(1).standard_normal((300, 2))
    y_step = _step_run(plant, u)
    y_block = plant.simulate(u)
    scale = np.abs(y_block).max()
    np.testing.assert_allclose(y_step, y_block, rtol=0, atol=1e-10 * scale)


def test_state_space_block_equals_stepping_and_truth() -> None:
    plant = mimo.seed004_siso_plant(sigma=0.1, seed=2)
    u = np.random.default_rng(3).standard_normal((200, 1))
    np.testing.assert_allclose(_step_run(plant, u), plant.simulate(u), rtol=0, atol=1e-10)
    # impulse and noise impulse against C A^{k-1} B, C A^{k-1} K and an impulse run
    s = mimo.SEED004_SISO
    A, B, C, D, K = (np.array(s[k]) for k in "ABCDK")
    g, lk = plant.impulse(30), plant.noise_impulse(30)
    assert g.shape == (30, 1, 1) and lk.shape == (30, 1, 1)
    assert g[0, 0, 0] == D[0, 0] and lk[0, 0, 0] == 1.0
    for k in range(1, 30):
        Ak = np.linalg.matrix_power(A, k - 1)
        assert abs(g[k, 0, 0] - (C @ Ak @ B)[0, 0]) < 1e-12
        assert abs(lk[k, 0, 0] - (C @ Ak @ K)[0, 0]) < 1e-12
    imp = np.zeros((30, 1))
    imp[0] = 1.0
    quiet = mimo.seed004_siso_plant(sigma=0.0)
    np.testing.assert_allclose(quiet.simulate(imp)[:, 0], g[:, 0, 0], rtol=0, atol=1e-12)
    np.testing.assert_allclose(plant.step(30)[:, 0, 0], np.cumsum(g[:, 0, 0]), atol=1e-15)
    dc = (C @ np.linalg.solve(np.eye(3) - A, B) + D)[0, 0]
    assert abs(plant.dc_gain()[0, 0] - dc) < 1e-12 and abs(dc - 0.75332) < 1e-5


@pytest.mark.property
@given(
    gains=st.lists(st.floats(-5, 5), min_size=2, max_size=2),
    taus=st.lists(st.floats(0.1, 20.0), min_size=2, max_size=2),
    thetas=st.lists(st.floats(0.0, 6.0), min_size=2, max_size=2),
    T=st.floats(0.2, 3.0),
    seed=st.integers(0, 100),
)
def test_random_first_order_block_equals_stepping(
    gains: list[float], taus: list[float], thetas: list[float], T: float, seed: int
) -> None:
    els = [(g, t, th) for g, t, th in zip(gains, taus, thetas, strict=True)]
    plant = mimo.MimoPlant.transfer_matrix([els], T, sigma=0.1, seed=seed)  # 1 x 2
    u = np.random.default_rng(seed).standard_normal((40, 2))
    yb = plant.simulate(u)
    np.testing.assert_allclose(_step_run(plant, u), yb, rtol=0,
                               atol=1e-9 * max(1.0, np.abs(yb).max()))  # fmt: skip


# ---- DMC ---------------------------------------------------------------------------------------


@pytest.mark.parametrize(("gamma", "lam"), [(1.0, 3.0), (2.0, 0.5), (0.7, 0.0)])
def test_siso_dmc_equals_project_dmc(gamma: float, lam: float) -> None:
    """One builder (dmcmatrices.dmc_matrices), the same operations for equal weights: the 1x1
    MimoDMC's G, M, K are the SISO DMC's bit for bit; the moves to 1e-12 (the SISO law is a dot
    product K·e, the MIMO one a matrix-vector product: summation order, rounding level; relative
    to |u|)."""
    plant = mimo.MimoPlant.transfer_matrix([[(1.0, 1.0, 0.1)]], 0.1)
    s = mimo.dmc_step_model(plant, 60)
    ref = DMC(step_response=s[:, 0, 0], p=50, m=5, gamma=gamma, lam=lam)
    ours = mimo.MimoDMC(s, p=50, m=5, gamma=gamma, lam=lam)
    np.testing.assert_array_equal(ours.G, ref.G)
    np.testing.assert_array_equal(ours.M, ref.M)
    np.testing.assert_array_equal(ours.K[0], ref.K)
    rng = np.random.default_rng(0)
    for _ in range(200):
        y, r = rng.standard_normal(2)
        u_ref = ref.step(y, r)
        assert abs(ours.step(np.array([y]), np.array([r]))[0] - u_ref) < 1e-12 * max(1, abs(u_ref))


def _dmc_reference(s: np.ndarray, p: int, m: int, gamma: np.ndarray, lam: np.ndarray):  # type: ignore[no-untyped-def]
    """Independent computation: G, M block by block from their definitions, K as the least-squares
    solution of ``[Γ̄ G; Λ̄] Δ ≈ [Γ̄ e; 0]`` (numpy lstsq, no normal equations)."""
    n, ny, nu = s.shape

    def S(k: int) -> np.ndarray:
        return np.zeros((ny, nu)) if k <= 0 else s[min(k, n) - 1]

    G = np.zeros((p * ny, m * nu))
    M = np.zeros((p * ny, (n - 1) * nu))
    for j in range(1, p + 1):
        rows = slice((j - 1) * ny, j * ny)
        for k in range(m):
            G[rows, k * nu : (k + 1) * nu] = S(j - k)
        for i in range(1, n):
            M[rows, (i - 1) * nu : i * nu] = S(j + i) - S(i)
    wg = np.diag(np.tile(gamma, p))
    A = np.vstack([wg @ G, np.diag(np.tile(lam, m))])
    B = np.vstack([wg, np.zeros((m * nu, p * ny))])
    K = np.linalg.lstsq(A, B, rcond=None)[0][:nu]
    return G, M, K


@pytest.mark.parametrize(
    ("gamma", "lam"), [([1.0, 2.5], [0.5, 3.0]), (1.5, 2.0), ([1.0, 1.0], [0.0, 0.7])]
)
def test_dmc_matrices_against_independent_computation(gamma: object, lam: object) -> None:
    """The builder's G, M (exact copies / differences of the coefficients) and K (to 1e-9 of its
    size: lstsq against the normal equations) for a 2x2 model, unequal and equal weights."""
    rng = np.random.default_rng(3)
    s = np.cumsum(rng.standard_normal((25, 2, 2)), axis=0)
    g = np.broadcast_to(np.asarray(gamma, dtype=float), (2,))
    lm = np.broadcast_to(np.asarray(lam, dtype=float), (2,))
    mats = dmc_matrices(s, 12, 4, np.array(g), np.array(lm))
    G, M, K = _dmc_reference(s, 12, 4, g, lm)
    np.testing.assert_array_equal(mats.G, G)
    np.testing.assert_array_equal(mats.M, M)
    np.testing.assert_allclose(mats.K, K, rtol=0, atol=1e-9 * np.abs(K).max())
    np.testing.assert_allclose(mats.H @ mats.H.T, mats.H.T @ mats.H, rtol=1e-12)  # symmetric
    assert mats.cond == pytest.approx(np.linalg.cond(mats.H), rel=1e-12)
    dmc = mimo.MimoDMC(s, p=12, m=4, gamma=gamma, lam=lam)  # type: ignore[arg-type]
    np.testing.assert_array_equal(dmc.K, mats.K)
    dmc.replace_model(s[:20])  # the same builder on a model switch
    np.testing.assert_array_equal(dmc.K, dmc_matrices(s[:20], 12, 4, dmc.gamma, dmc.lam).K)


def test_dmc_dynamic_matrix_is_clsubspace_layout() -> None:
    """p = m = N: the builder's G is clsubspace.dynamic_matrix (the identification's output)."""
    s = np.cumsum(np.random.default_rng(5).standard_normal((8, 2, 3)), axis=0)
    np.testing.assert_array_equal(dmc_matrices(s, 8, 8, 1.0, 1.0).G, dynamic_matrix(s))


def test_dmc_ill_posed_one_line_both_classes() -> None:
    s = np.r_[np.zeros(4), np.ones(6)]  # dead time 4 > p = 3: G = 0, H = 0 for lam = 0
    with pytest.raises(ParameterError, match=r"^lam=0.0 with m=2, p=3 and this step_response "):
        DMC(step_response=s, p=3, m=2)
    with pytest.raises(ParameterError, match=r"^lam=\[0.0\] with m=2, p=3 and this step_model "):
        mimo.MimoDMC(s, p=3, m=2)
    dmc = mimo.MimoDMC(np.r_[np.zeros(1), np.ones(9)], p=3, m=2)
    with pytest.raises(ParameterError, match="ill-posed") as info:
        dmc.replace_model(s)  # the switch to an ill-posed model is refused, the law kept
    assert "\n" not in str(info.value)
    assert dmc.step_model.shape == (10, 1, 1) and dmc.step_model[1, 0, 0] == 1.0
    with pytest.raises(ParameterError, match="m <= p <= N"):
        dmc_matrices(s, 11, 2, 1.0, 0.0)


def test_mimo_dmc_no_offset_with_model_error_and_output_disturbance() -> None:
    plant = mimo.seed004_column_plant(sigma=1.0)
    off = mimo.MimoPlant.transfer_matrix(mimo.scaled_first_order(mimo.SEED004_COLUMN["G"]), 2.0)
    dmc = mimo.MimoDMC(mimo.dmc_step_model(off, 60), p=30, m=5, lam=3.0)
    n = 400
    r = np.tile([1.0, -0.5], (n, 1))
    eps = np.zeros((n, 1))
    eps[150:] = 0.2  # a constant disturbance from sample 150 through H(s)
    _, y = mimo.simulate_loop(plant, dmc, r, eps=eps)
    np.testing.assert_allclose(y[-1], [1.0, -0.5], rtol=0, atol=1e-6)
    assert abs(y[149, 0] - 1.0) < 1e-4  # (nearly) settled before the disturbance


def test_column_dmc_iae_true_vs_model_off() -> None:
    true = mimo.column_dmc_iae(samples=150)
    off = mimo.MimoPlant.transfer_matrix(mimo.scaled_first_order(mimo.SEED004_COLUMN["G"]), 2.0)
    worse = mimo.column_dmc_iae(mimo.dmc_step_model(off, 60), samples=150)
    assert true > 0.0 and worse > 1.1 * true
    # the true model passed explicitly is the same call
    plant = mimo.seed004_column_plant(sigma=0.0)
    assert mimo.column_dmc_iae(mimo.dmc_step_model(plant, 60), samples=150) == true


# ---- the seed's loops ---------------------------------------------------------------------------


def test_siso_loop_solves_the_algebraic_loop_exactly() -> None:
    """The recorded u is the seed's PID on the recorded y, r (D ≠ 0: y(t) depends on u(t))."""
    loop = mimo.seed004_siso(1, samples=300)
    pid = PID(kp=0.1, ki=0.08, kd=0.08, sample_time=1.0)
    u = pid.run(loop.y[:, 0], loop.r[:, 0])
    np.testing.assert_allclose(loop.u[:, 0], u, rtol=0, atol=1e-12)
    plant = mimo.seed004_siso_plant(sigma=0.1, seed=1)
    np.testing.assert_allclose(plant.simulate(loop.u), loop.y, rtol=0, atol=1e-10)


@pytest.mark.parametrize(
    ("name", "m", "l", "p", "rows"),
    [
        ("seed004-siso", 1, 1, 1, 30),
        ("seed004-column", 2, 2, 1, 50),
        ("seed004-tank", 1, 1, 2, 200),
    ],
)
def test_scenarios_shapes_and_reproducible(name: str, m: int, l: int, p: int, rows: int) -> None:
    a = mimo.build_seed004(name, seed=3, samples=250)
    b = mimo.build_seed004(name, seed=3, samples=250)
    c = mimo.build_seed004(name, seed=4, samples=250)
    assert len(a) == 250 and a.t.shape == (250,) and a.r.shape == (250, m)
    assert a.u.shape == (250, l) and a.y.shape == (250, m)
    assert a.impulse.shape == a.step.shape == (rows, m, l)
    assert a.noise_impulse.shape == (rows, m, p) and a.noise_sigma.shape == (p,)
    np.testing.assert_array_equal(a.y, b.y)
    np.testing.assert_array_equal(a.u, b.u)
    np.testing.assert_array_equal(a.r, c.r)
    assert not np.array_equal(a.y, c.y)
    assert np.all(np.diff(a.t) > 0)


def test_default_lengths_follow_rows_and_cols() -> None:
    assert len(mimo.seed004_siso()) == 2 * 30 + 2000 + 1  # what clsubspace needs for i, j
    col = mimo.seed004_column(samples=200)
    assert col.sample_time == 2.0 and col.t[1] == 2.0
    assert set(np.unique(col.r)) == {-1.0, 1.0}


def test_rbs_channels_uncorrelated_at_small_lags() -> None:
    r = mimo.rbs_setpoints(2000, 2, registers=10, divider=1)
    assert set(np.unique(r)) == {-1.0, 1.0}
    for lag in range(0, 50):
        c = np.mean(r[lag:, 0] * r[: r.shape[0] - lag, 1])
        assert abs(c) < 0.1


def test_tank_operating_point_and_step_test() -> None:
    p = mimo.TankParams()
    assert (p.u0, p.gain, p.tau) == (50.0, 1.0, 40.0)
    lin = mimo.tank_linear_plant(p)
    s_lin = lin.step(200)[:, 0, 0]
    np.testing.assert_allclose(s_lin, 1 - np.exp(-np.arange(200) / 40.0), atol=1e-12)
    # small step: the nonlinear tank equals its linearisation to first order in du
    s_small = mimo.tank_step_test(200, du=0.01)
    np.testing.assert_allclose(s_small, s_lin, rtol=0, atol=2e-4)
    s_big = mimo.tank_step_test(200, du=5.0)
    assert s_big[-1] > s_lin[-1]  # K grows with the level: 2√h/c


# ---- bad parameters ----------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("call", "words"),
    [
        (lambda: mimo.first_order(1.0, -1.0), "tau"),
        (lambda: mimo.MimoPlant.transfer_matrix([[(1, 1, 0)]], 0.0), "sample_time"),
        (lambda: mimo.MimoPlant.transfer_matrix([[(1, 1, 0)], [(1, 1)]], 1.0), "elements[1][0]"),
        (lambda: mimo.MimoPlant.transfer_matrix([[(1, 1, 0)], []], 1.0), "elements[1]"),
        (lambda: mimo.MimoPlant([[1, 0]], [[1]], [[1]]), "A must be square"),
        (lambda: mimo.MimoDMC(np.ones((10, 1, 1)), p=5, m=6), "control horizon"),
        (lambda: mimo.MimoDMC(np.ones((3, 1, 1)), p=5, m=2), "N >= p"),
        (lambda: mimo.MimoDMC(np.ones((10, 2, 2)), p=5, m=2, lam=[1, 2, 3]), "lam"),
        (lambda: mimo.seed004_siso(samples=3), "samples"),
        (lambda: mimo.build_seed004("nope"), "unknown seed 004 scenario"),
        (lambda: mimo.tank_step_test(10, du=0.0), "du"),
        (lambda: mimo.TankParams(area=-1.0).check(), "area"),
        (lambda: mimo.rbs_setpoints(10, 0), "channels"),
    ],
)
def test_bad_parameters_one_line(call: object, words: str) -> None:
    with pytest.raises(ParameterError) as info:
        call()  # type: ignore[operator]
    msg = str(info.value)
    assert words in msg and "\n" not in msg


def test_bad_loop_inputs() -> None:
    plant = mimo.seed004_column_plant()
    dmc = mimo.MimoDMC(mimo.dmc_step_model(plant, 40), p=20, m=3, lam=1.0)
    with pytest.raises(ParameterError, match="r must have shape"):
        mimo.simulate_loop(plant, dmc, np.zeros((10, 3)))
    with pytest.raises(ParameterError, match="u must be finite"):
        plant.simulate(np.full((5, 2), np.nan))
    siso = mimo.SisoLoopController(PID(kp=1.0, sample_time=1.0))
    with pytest.raises(ParameterError, match="controller is 1x1"):
        mimo.simulate_loop(plant, siso, np.zeros((10, 2)))


# ---- clid simulate ------------------------------------------------------------------------------


def test_cli_simulate_seed004_refuses_siso_only_flags() -> None:
    from test.rosutil import clid

    proc = clid("simulate", "--scenario", "seed004-tank", "--out", "/nonexistent/x.csv",
                "--hold-fraction", "0.1", check=False)  # fmt: skip
    assert proc.returncode != 0
    assert proc.stderr.strip().count("\n") == 0 and "--hold-fraction" in proc.stderr


def test_cli_simulate_seed004_column_csv(tmp_path: object) -> None:
    import pathlib

    from test.rosutil import clid

    out = pathlib.Path(str(tmp_path)) / "column.csv"
    clid("simulate", "--scenario", "seed004-column", "--samples", "300", "--seed", "2",
         "--out", str(out))  # fmt: skip
    with out.open() as f:
        header = f.readline().strip().split(",")
    data = np.loadtxt(out, delimiter=",", skiprows=1)
    loop = mimo.build_seed004("seed004-column", seed=2, samples=300)
    assert header == ["t", "r1", "r2", "u1", "u2", "y1", "y2"]
    want = np.column_stack([loop.t, loop.r, loop.u, loop.y])
    np.testing.assert_allclose(data, want, rtol=1e-15, atol=0)


def test_dmc_replace_model_is_bumpless() -> None:
    """dmc.model_source: identified — a new model between samples keeps u(t-1) and the moves."""
    plant = mimo.seed004_column_plant(sigma=0.0)
    true = mimo.dmc_step_model(plant, 60)
    off = mimo.MimoPlant.transfer_matrix(mimo.scaled_first_order(mimo.SEED004_COLUMN["G"]), 2.0)
    r = np.tile([1.0, 0.0], (200, 1))
    ref = mimo.MimoDMC(true, p=30, m=5, lam=3.0)
    u_ref, _ = mimo.simulate_loop(plant, ref, r)
    # the same model again: nothing changes, bit for bit
    plant.reset()
    dmc = mimo.MimoDMC(true, p=30, m=5, lam=3.0)
    u1, _ = mimo.simulate_loop(plant, dmc, r[:80])
    dmc.replace_model(true.copy())
    u2, _ = mimo.simulate_loop(plant, dmc, r[80:])
    np.testing.assert_array_equal(np.vstack([u1, u2]), u_ref)
    # from the 50 % off model to a shorter true one at sample 80: no jump beyond one move
    plant.reset()
    dmc = mimo.MimoDMC(mimo.dmc_step_model(off, 60), p=30, m=5, lam=3.0)
    u1, _ = mimo.simulate_loop(plant, dmc, r[:80])
    dmc.replace_model(true[:50])
    assert dmc.du_hist.size == 49 * 2
    u2, y2 = mimo.simulate_loop(plant, dmc, r[80:])
    jump = np.abs(u2[0] - u1[-1]).max()
    assert jump < np.abs(np.diff(u1, axis=0)).max() + 1e-12
    np.testing.assert_allclose(y2[-1], [1.0, 0.0], atol=1e-6)
    with pytest.raises(ParameterError, match="like the current one"):
        dmc.replace_model(np.ones((40, 1, 2)))


def test_plant_call_order() -> None:
    from clid_ros.core.plants import PlantCallOrderError

    plant = mimo.seed004_siso_plant()
    with pytest.raises(PlantCallOrderError, match="before free_output"):
        plant.advance([0.0])
    plant.free_output()
    with pytest.raises(PlantCallOrderError, match="twice"):
        plant.free_output()
    r = mimo.rbs_setpoints(20, 2, offset=[-1.0, 3.0], registers=3)
    assert set(np.unique(r[:, 0])) == {-2.0, 0.0} and set(np.unique(r[:, 1])) == {2.0, 4.0}
