"""RST pole placement (clid_ros.core.design) and ``clid design``.

References: the Bezout identity itself (P recomputed from R, S and the model, 1e-10), the r → y
static gain, and margins recomputed here on a 20 000-point grid by direct polynomial evaluation
(relative tolerance 1e-3: the grid's spacing π/20000 bounds the peak's and the crossovers' error
far below that on these smooth responses)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from hypothesis import assume, given
from hypothesis import strategies as st

from clid_ros.cli import main, parse_poly
from clid_ros.core.controllers import (
    RSTController,
    half_rule_fopdt,
    imc_pid_fopdt,
    make_controller,
    step_response_from_tf,
)
from clid_ros.core.design import design, design_rst, desired_poles, fopdt_from_model, margins
from clid_ros.core.errors import ParameterError
from clid_ros.core.performance import predict_performance
from clid_ros.core.plants import zoh_discretize
from clid_ros.core.poly import padd, pmul, trim
from clid_ros.core.scenarios import SCENARIOS, build

SIMUBF = SCENARIOS["simubf"]["plant"]
A_SIMUBF, B_SIMUBF = SIMUBF["A"], SIMUBF["B"]


def evalq(p, w):
    """p(e^{-jw}) = Σ p_k e^{-jwk}, written out (independent of poly.TransferFunction)."""
    k = np.arange(len(p))
    return np.exp(-1j * np.outer(w, k)) @ np.asarray(p, dtype=float)


def grid_margins(A, B, R, S, n=20000):
    w = np.linspace(math.pi / n, math.pi, n)
    a, b, r, s = (evalq(x, w) for x in (A, B, R, S))
    syp = a * s / (a * s + b * r)
    dm = 1.0 / np.max(np.abs(syp))
    L = b * r / (a * s)
    g = np.abs(L) - 1.0
    delays = []
    for k in np.flatnonzero(g[:-1] * g[1:] < 0):
        f = g[k] / (g[k] - g[k + 1])
        wc = w[k] + f * (w[k + 1] - w[k])
        ph = np.angle(L[k]) + f * (np.angle(L[k + 1]) - np.angle(L[k]))
        delays.append(((math.pi + ph) % (2 * math.pi)) / wc)
    return dm, min(delays, default=math.inf)


def check_placement(A, B, d):
    P = padd(pmul(A, d.S), pmul(B, d.R))
    spec = np.zeros(P.size)
    spec[: len(d.P)] = d.P
    assert np.max(np.abs(P - spec)) <= 1e-10
    assert d.S[0] == 1.0  # S' monic
    # r -> y is B T / P: static gain 1
    assert np.sum(B) * d.T[0] / np.sum(P) == pytest.approx(1.0, abs=1e-12)


def test_desired_pair_is_exp_of_continuous_poles():
    w0, z, ts = 0.7, 0.6, 0.5
    s = -z * w0 + 1j * w0 * math.sqrt(1 - z * z)
    zz = np.exp(s * ts)
    P = desired_poles(w0, z, ts)
    assert P.tolist() == pytest.approx([1.0, -2 * zz.real, abs(zz) ** 2], abs=1e-14)


@pytest.mark.parametrize("open_nyquist", [False, True])
@pytest.mark.parametrize("aux", [(), (0.2,), (0.3, -0.1)])
def test_simubf_placement_and_margins(aux, open_nyquist):
    d = design_rst(A_SIMUBF, B_SIMUBF, bandwidth=0.5, damping=0.8, sample_time=1.0,
                   aux_poles=aux, open_nyquist=open_nyquist, min_modulus_margin=0.0)  # fmt: skip
    check_placement(A_SIMUBF, B_SIMUBF, d)
    assert np.sum(d.S) == pytest.approx(0.0, abs=1e-12)  # the integrator
    if open_nyquist:
        assert np.polyval(d.R[::-1], -1.0) == pytest.approx(0.0, abs=1e-12)
    dm, dtau = grid_margins(A_SIMUBF, B_SIMUBF, d.R, d.S)
    assert d.modulus_margin == pytest.approx(dm, rel=1e-3)
    assert d.delay_margin_samples == pytest.approx(dtau, rel=1e-3)
    assert d.delay_margin_s == pytest.approx(d.delay_margin_samples * 1.0)


def test_simubf_near_landau_controller():
    """Landau's SIMUBF RST (seed 001, "File SIMUBF") is close to a pole placement on the same
    plant: the design's R and S are within 0.1 of it at ω0 = 0.5, ζ = 0.8 (orientation check)."""
    d = design_rst(A_SIMUBF, B_SIMUBF, bandwidth=0.5, damping=0.8, sample_time=1.0)
    ref = SCENARIOS["simubf"]["controller"]
    assert np.max(np.abs(np.array(d.R) - ref["R"])) < 0.1
    assert np.max(np.abs(np.array(d.S) - ref["S"])) < 0.1


roots_st = st.floats(-0.95, 0.95)


@pytest.mark.property
@given(
    a_roots=st.lists(roots_st, min_size=1, max_size=3),
    b_roots=st.lists(roots_st, min_size=0, max_size=2),
    delay=st.integers(0, 2),
    gain=st.floats(0.2, 3.0),
    w0=st.floats(0.1, 1.5),
    zeta=st.floats(0.3, 1.5),
    integrator=st.booleans(),
)
def test_random_coprime_models(a_roots, b_roots, delay, gain, w0, zeta, integrator):
    poles_s = a_roots + ([1.0] if integrator else [])
    # coprime, well separated: every zero of B 0.2 away from every pole of A Hs
    assume(all(abs(z - p) >= 0.2 for z in b_roots for p in poles_s))
    A = pmul(*[[1.0, -p] for p in a_roots])
    B = np.concatenate([np.zeros(delay + 1), gain * pmul(*[[1.0, -z] for z in b_roots])])
    # the minimal-degree solution places deg(A Hs) + deg(B) - 1 poles: at least the pair
    assume(len(trim(A)) - 1 + integrator >= 1)  # deg(A Hs) = 0: R = 0, refused
    assume(len(trim(A)) - 1 + integrator + len(trim(B)) - 1 - 1 >= 2)
    d = design_rst(A, B, bandwidth=w0, damping=zeta, sample_time=1.0, integrator=integrator,
                   min_modulus_margin=0.0)  # fmt: skip
    check_placement(A, B, d)


def test_too_low_order_refused():
    with pytest.raises(ParameterError, match="P has degree 2"):
        design_rst([1.0, -0.5], [0.0, 1.0], bandwidth=0.5, sample_time=1.0, integrator=False)
    with pytest.raises(ParameterError, match="R = 0"):
        design_rst([1.0], [0.0, 0.0, 1.0], bandwidth=0.5, sample_time=1.0, integrator=False)


def test_common_factor_refused():
    A = pmul([1, -0.5], [1, -0.8])
    B = np.concatenate([[0.0], pmul([1, 0.2], [1, -0.5])])
    with pytest.raises(ParameterError, match="common factor"):
        design_rst(A, B, bandwidth=0.5, sample_time=1.0)


def test_fixed_part_sharing_a_factor_refused():
    """Hr = 1 + q⁻¹ against a B with its zero at z = −1: B·Hr has a double root where A·Hs has
    none, but a fixed part cancelling a plant factor is the same pole-zero cancellation when it
    meets A: Hs = 1 − q⁻¹ on a plant whose B vanishes at z = 1."""
    A = [1.0, -0.5]
    with pytest.raises(ParameterError, match="common factor"):
        design_rst(A, [0.0, 1.0, -1.0], bandwidth=0.3, sample_time=1.0)  # B(1) = 0 meets Hs


def test_integrating_plant():
    A = pmul([1, -1], [1, -0.5])
    B = [0.0, 1.0, 0.3]
    for integrator in (True, False):
        d = design_rst(A, B, bandwidth=0.3, sample_time=1.0, integrator=integrator,
                       min_modulus_margin=0)  # fmt: skip
        check_placement(A, B, d)


def test_low_modulus_margin_refused():
    with pytest.raises(ParameterError, match=r"modulus margin dM = 0\.3"):
        design_rst(A_SIMUBF, B_SIMUBF, bandwidth=1.2, damping=0.9, sample_time=1.0)


@pytest.mark.parametrize(
    "kw, match",
    [
        ({"bandwidth": 0.0}, "bandwidth"),
        ({"bandwidth": float("nan")}, "bandwidth"),
        ({"bandwidth": 4.0}, "Nyquist"),
        ({"damping": -1.0}, "damping"),
        ({"aux_poles": (1.2,)}, "unit circle"),
        ({"aux_poles": (0.1, 0.2, 0.3, 0.4)}, "degree"),
    ],
)
def test_bad_specification(kw, match):
    args = {"bandwidth": 0.5, "sample_time": 1.0, **kw}
    with pytest.raises(ParameterError, match=match):
        design_rst(A_SIMUBF, B_SIMUBF, **args)


def _identified_model(tmp_path, capsys):
    csv, model = tmp_path / "f.csv", tmp_path / "m.json"
    assert main(["simulate", "--scenario", "simubf", "--out", str(csv)]) == 0
    capsys.readouterr()
    assert main(["identify", str(csv), "--scenario", "simubf", "--json"]) == 0
    model.write_text(capsys.readouterr().out)
    return model, json.loads(model.read_text())


def test_cli_on_identified_model(tmp_path, capsys):
    model, m = _identified_model(tmp_path, capsys)
    rc = main(["design", str(model), "--method", "rst", "--bandwidth", "0.5", "--damping", "0.8",
               "--sample-time", "1", "--json"])  # fmt: skip
    assert rc == 0
    out = json.loads(capsys.readouterr().out)
    ref = design_rst(m["A"], m["B"], bandwidth=0.5, damping=0.8, sample_time=1.0)
    gen = design("rst", m["A"], m["B"], sample_time=1.0, authority=0.5, damping=0.8,
                 detune=False)  # fmt: skip
    pred = predict_performance(m["A"], m["B"], gen.rst(), injection=m["injection"],
                               noise_variance=m["error_variance"])  # fmt: skip
    assert out == json.loads(json.dumps({**gen.as_dict(), "predicted": pred.as_dict()}))
    for key in "RST":  # the generic design is design_rst's
        assert out[key] == ref.as_dict()[key]
    assert out["extra"]["P"] == ref.P
    check_placement(m["A"], m["B"], ref)
    assert main(["design", str(model), "--bandwidth", "0.5", "--damping", "0.8",
                 "--sample-time", "1"]) == 0  # fmt: skip
    text = capsys.readouterr().out
    assert text.startswith("--R=") and "modulus margin" in text and "delay margin" in text
    assert "predicted variances: output" in text
    flags = dict(f[2:].split("=", 1) for f in text.splitlines()[0].split())
    for name in "RST":  # the printed flags round-trip exactly (clid identify --R=… --S=… --T=…)
        assert parse_poly(flags[name], name) == out[name]


@pytest.mark.parametrize(
    "argv, method, authority, opts",
    [
        (["--method", "pid", "--lam", "2", "--detune"], "pid", 2.0, {}),
        (["--method", "dmc", "--lam", "1"], "dmc", 1.0, {}),
        (["--method", "dmc", "--lam", "2", "--p", "30", "--m", "3", "--gamma", "2",
          "--model-horizon", "80"], "dmc", 2.0, {"p": 30, "m": 3, "gamma": 2.0,
                                                 "model_horizon": 80}),
    ],
)  # fmt: skip
def test_cli_pid_dmc_round_trip(tmp_path, capsys, argv, method, authority, opts):
    """``clid design --method pid|dmc --json`` is design() + predict_performance(); the
    controller it prints rebuilds with make_controller to the same RST; the text output's flags
    round-trip."""
    model, m = _identified_model(tmp_path, capsys)
    args = ["design", str(model), *argv, "--sample-time", "1", "--injection", "actuator",
            "--excitation-variance", "0.5", "--noise-variance", "0.1"]  # fmt: skip
    assert main([*args, "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    ref = design(method, m["A"], m["B"], sample_time=1.0, authority=authority,
                 detune="--detune" in argv, **opts)  # fmt: skip
    pred = predict_performance(m["A"], m["B"], ref.rst(), injection="actuator",
                               excitation_variance=0.5, noise_variance=0.1)  # fmt: skip
    assert out == json.loads(json.dumps({**ref.as_dict(), "predicted": pred.as_dict()}))
    ctrl = make_controller(out["controller"]["type"], **out["controller"]["settings"])
    rst = ctrl.to_rst()
    for name in "RST":
        assert getattr(rst, name).tolist() == out[name]
    assert main(args) == 0
    text = capsys.readouterr().out
    flags = dict(f[2:].split("=", 1) for f in text.splitlines()[0].split())
    for name in "RST":
        assert parse_poly(flags[name], name) == out[name]
    assert f"controller: {method}" in text and "predicted variances: output" in text


def _err(capsys, argv):
    try:
        rc = main(argv)
    except SystemExit as exc:  # a usage error (argparse): one line, status 2 as well
        rc = exc.code
    assert rc == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("clid design: error:"), err
    return err


def test_cli_errors(tmp_path, capsys):
    good = tmp_path / "good.json"
    good.write_text(json.dumps({"A": A_SIMUBF, "B": B_SIMUBF, "d": 0}))
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    noB = tmp_path / "nob.json"
    noB.write_text(json.dumps({"A": A_SIMUBF}))
    ts = ["--sample-time", "1"]
    assert "missing.json" in _err(capsys, ["design", str(tmp_path / "missing.json"),
                                           "--bandwidth", "0.5", *ts])  # fmt: skip
    assert "not JSON" in _err(capsys, ["design", str(bad), "--bandwidth", "0.5", *ts])
    assert "'B' missing" in _err(capsys, ["design", str(noB), "--bandwidth", "0.5", *ts])
    assert "--bandwidth" in _err(capsys, ["design", str(good), "--bandwidth", "-1", *ts])
    assert "--bandwidth" in _err(capsys, ["design", str(good), "--bandwidth", "abc", *ts])
    assert "no sample time" in _err(capsys, ["design", str(good), "--bandwidth", "0.5"])
    assert "modulus margin" in _err(capsys, ["design", str(good), "--bandwidth", "1.2", *ts])
    for method in ("pid", "dmc"):
        assert "--bandwidth applies to --method rst only" in _err(
            capsys, ["design", str(good), "--method", method, "--bandwidth", "0.5", *ts]
        )
        assert f"--method {method} needs --lam" in _err(
            capsys, ["design", str(good), "--method", method, *ts]
        )
        assert "--lam" in _err(capsys, ["design", str(good), "--method", method, "--lam", "0",
                                        *ts])  # fmt: skip
    assert "--method rst needs --bandwidth" in _err(capsys, ["design", str(good), *ts])
    assert "--lam applies to --method pid/dmc only" in _err(
        capsys, ["design", str(good), "--bandwidth", "0.5", "--lam", "1", *ts]
    )
    assert "--p applies to --method dmc only" in _err(
        capsys, ["design", str(good), "--method", "pid", "--lam", "1", "--p", "10", *ts]
    )
    assert "--m" in _err(capsys, ["design", str(good), "--method", "dmc", "--lam", "1",
                                  "--p", "3", "--m", "5", *ts])  # fmt: skip
    dmc = ["design", str(good), "--method", "dmc", "--lam", "1", "--p", "30"]
    assert "--model-horizon" in _err(capsys, [*dmc, "--model-horizon", "10", *ts])
    assert "--excitation-variance" in _err(
        capsys, ["design", str(good), "--bandwidth", "0.5", "--excitation-variance", "-1", *ts]
    )
    assert "detune is off" in _err(capsys, ["design", str(good), "--method", "pid", "--lam",
                                            "0.5", *ts])  # fmt: skip


# -- the generic design: fopdt, pid, dmc, detuning ---------------------------------------------


@pytest.mark.parametrize(
    "k, tau, theta, ts",
    [(2.0, 3.0, 1.5, 0.5), (-0.7, 1.0, 0.0, 0.1), (1.0, 1.0, 0.1, 0.1), (5.0, 0.3, 2.0, 1.0)],
)
def test_fopdt_exact_on_a_sampled_fopdt(k, tau, theta, ts):
    """ZOH of k e^{-θs}/(τs+1) with θ a multiple of Ts: the fit has zero residual there."""
    B, A = zoh_discretize([k], [tau, 1.0], ts, dead_time=theta)
    kf, tf_, thf = fopdt_from_model(A, B, ts)
    assert kf == pytest.approx(k, rel=1e-12)
    assert tf_ == pytest.approx(tau, rel=1e-8)
    assert thf == pytest.approx(theta, abs=1e-8 * max(theta, ts))


def test_fopdt_of_fifth_order_lag_against_half_rule():
    """1/(s+1)^5 at Ts = 1: k exact; τ + θ (the mean residence time Σ τ_i = 5 the half rule keeps)
    within 5 %; τ within 1.2 s and θ within 1.0 s of the half rule's (1.5, 3.5), the fit putting
    less of the lag into the delay (τ ≈ 2.61, θ ≈ 2.60)."""
    B, A = zoh_discretize([1.0], [1.0, 5.0, 10.0, 10.0, 5.0, 1.0], 1.0)
    k, tau, theta = fopdt_from_model(A, B, 1.0)
    hk, htau, htheta = half_rule_fopdt(1.0, [1.0] * 5)
    assert k == pytest.approx(hk, rel=1e-9)
    assert tau + theta == pytest.approx(htau + htheta, rel=0.05)
    assert abs(tau - htau) <= 1.2 and abs(theta - htheta) <= 1.0


def test_fopdt_refuses_unstable_and_integrating_models():
    with pytest.raises(ParameterError, match="stable model"):
        fopdt_from_model([1.0, -1.2], [0.0, 1.0], 1.0)
    with pytest.raises(ParameterError, match="stable model"):
        fopdt_from_model([1.0, -1.0], [0.0, 1.0], 1.0)


def test_rst_design_is_design_rst():
    d = design("rst", A_SIMUBF, B_SIMUBF, sample_time=1.0, authority=0.5, damping=0.8)
    ref = design_rst(A_SIMUBF, B_SIMUBF, bandwidth=0.5, damping=0.8, sample_time=1.0)
    assert (d.R, d.S, d.T) == (ref.R, ref.S, ref.T)
    assert not d.detuned and d.authority == d.requested_authority == 0.5
    assert d.modulus_margin == ref.modulus_margin
    # the dominant pair is the specified one: its |ln z| / Ts is ω0
    assert d.bandwidth == pytest.approx(0.5, rel=1e-12)
    assert make_controller(d.controller["type"], **d.controller["settings"]).to_rst().R.tolist() \
        == d.R  # fmt: skip


def independent_pid_rst(s, ts):
    """R, S of the backward-Euler PID with filter written out from its gains (PID docstring)."""
    a = s["tf"] / (s["tf"] + ts)
    kd = s["kd"] / (s["tf"] + ts)
    S = np.convolve([1.0, -1.0], [1.0, -a])
    R = s["kp"] * S + s["ki"] * ts * np.array([1.0, -a, 0.0]) + kd * np.array([1.0, -2.0, 1.0])
    return R, S


def sorted_roots(p):
    r = np.roots(trim(np.asarray(p, dtype=float), 1e-13))
    return r[np.argsort(-np.abs(r), kind="stable")]


@pytest.mark.parametrize("scenario, lam", [("itcli5", 3.5), ("fopdt_mpc", 0.3), ("simubf", 5.0)])
def test_pid_design_poles_and_margins(scenario, lam):
    setup = build(scenario)
    A, B, ts = setup.truth.A, setup.truth.B, setup.sample_time
    d = design("pid", A, B, sample_time=ts, authority=lam, min_modulus_margin=0.0)
    k, tau, theta = fopdt_from_model(A, B, ts)
    ref = imc_pid_fopdt(k, tau, theta + ts / 2, lam, ts)
    assert d.controller == {"type": "pid", "settings": ref.settings()}
    R, S = independent_pid_rst(d.controller["settings"], ts)
    assert np.max(np.abs(R - d.R)) <= 1e-12 and np.max(np.abs(S - d.S)) <= 1e-12
    P = padd(np.convolve(A, S), np.convolve(B, R))
    expected = sorted_roots(P)
    got = np.array([complex(re, im) for re, im in d.poles])
    assert got.size == expected.size
    assert np.max(np.abs(np.abs(got) - np.abs(expected))) <= 1e-9
    for z in expected:  # the same set (conjugates may come in either order)
        assert np.min(np.abs(got - z)) <= 1e-9
    assert d.bandwidth == pytest.approx(abs(np.log(expected[0])) / ts, rel=1e-9)
    dm, dtau = grid_margins(A, B, d.R, d.S)
    assert d.modulus_margin == pytest.approx(dm, rel=1e-3)
    assert d.delay_margin_samples == pytest.approx(dtau, rel=1e-3)


def test_dmc_design_rst_reproduces_the_dmc():
    setup = build("fopdt_mpc")
    A, B, ts = setup.truth.A, setup.truth.B, setup.sample_time
    d = design("dmc", A, B, sample_time=ts, authority=3.0)
    s = d.controller["settings"]
    n = len(s["step_response"])
    assert (s["p"], s["m"], s["gamma"], s["lam"]) == (50, 5, 1.0, 3.0)
    assert n >= 50 and n == d.extra["model_horizon"]
    assert s["step_response"] == step_response_from_tf(B, A, n).tolist()
    k = np.sum(B) / np.sum(A)  # settled: the model's step response ends within 1e-3 of k
    assert abs(s["step_response"][-1] - k) <= 1e-3 * abs(k)
    dmc = make_controller("dmc", **s)
    rst = RSTController(d.rst())
    rng = np.random.default_rng(3)
    y, r = rng.normal(size=400), rng.normal(size=400)
    assert np.max(np.abs(dmc.run(y, r) - rst.run(y, r))) <= 1e-9
    dm, dtau = grid_margins(A, B, d.R, d.S)
    assert d.modulus_margin == pytest.approx(dm, rel=1e-3)
    assert d.delay_margin_samples == pytest.approx(dtau, rel=1e-3)


@pytest.mark.parametrize(
    "scenario, method, authority, factor, min_dm",
    [
        ("simubf", "rst", 1.2, 0.8, 0.5),
        ("simubf", "pid", 2.0, 1.25, 0.5),
        ("itcli5", "pid", 1.0, 1.25, 0.5),
        ("fopdt_mpc", "dmc", 0.05, 1.25, 0.6),  # a DMC holds 0.5 at any Λ on these models
    ],
)
def test_detuning_holds_the_margin(scenario, method, authority, factor, min_dm):
    """Below the margin the authority steps by the factor until the margin holds: the design
    returned has ΔM ≥ the minimum (also on the independent grid), the step before it does not."""
    setup = build(scenario)
    A, B, ts = setup.truth.A, setup.truth.B, setup.sample_time
    kw = {"sample_time": ts, "min_modulus_margin": min_dm}
    with pytest.raises(ParameterError, match="detune is off"):
        design(method, A, B, authority=authority, detune=False, **kw)
    d = design(method, A, B, authority=authority, **kw)
    assert d.detuned and d.requested_authority == authority
    steps = round(math.log(d.authority / authority) / math.log(factor))
    assert steps >= 1 and d.authority == pytest.approx(authority * factor**steps, rel=1e-12)
    assert d.modulus_margin >= min_dm
    assert grid_margins(A, B, d.R, d.S)[0] >= min_dm * (1 - 1e-3)
    with pytest.raises(ParameterError):  # one step less detuned: refused
        design(method, A, B, authority=d.authority / factor, detune=False, **kw)


def test_design_refusals():
    with pytest.raises(ParameterError, match="after 30 detuning steps"):
        design("pid", A_SIMUBF, B_SIMUBF, sample_time=1.0, authority=1.0, min_modulus_margin=1.0)
    with pytest.raises(ParameterError, match="stable model"):
        design("dmc", [1.0, -1.1], [0.0, 1.0], sample_time=1.0, authority=1.0)
    with pytest.raises(ParameterError, match="unknown pid option"):
        design("pid", A_SIMUBF, B_SIMUBF, sample_time=1.0, authority=1.0, damping=0.5)
    with pytest.raises(ParameterError, match="method must be"):
        design("lqg", A_SIMUBF, B_SIMUBF, sample_time=1.0, authority=1.0)
    with pytest.raises(ParameterError, match="authority"):
        design("rst", A_SIMUBF, B_SIMUBF, sample_time=1.0, authority=float("nan"))
    with pytest.raises(ParameterError, match="B\\[0\\]"):
        design("pid", A_SIMUBF, [1.0, 0.5], sample_time=1.0, authority=1.0)
    with pytest.raises(ParameterError, match="monic"):
        design("dmc", [2.0, 0.5], B_SIMUBF, sample_time=1.0, authority=1.0)


def test_design_as_dict_is_json():
    d = design("pid", A_SIMUBF, B_SIMUBF, sample_time=1.0, authority=6.0)
    out = json.loads(json.dumps(d.as_dict(), allow_nan=False))
    assert out["method"] == "pid" and out["extra"]["theta_design"] == d.extra["theta_design"]
    assert out["poles"] == d.poles


@pytest.mark.property
@given(
    a_roots=st.lists(st.floats(-0.9, 0.95), min_size=1, max_size=3),
    b_roots=st.lists(st.floats(-0.9, 0.9), min_size=0, max_size=2),
    delay=st.integers(0, 2),
    gain=st.floats(-3.0, 3.0).filter(lambda g: abs(g) >= 0.1),
    method=st.sampled_from(["rst", "pid", "dmc"]),
    log_authority=st.floats(-2.0, 1.0),
)
def test_design_holds_its_margin_or_refuses(a_roots, b_roots, delay, gain, method,
                                            log_authority):  # fmt: skip
    """On random stable models design() returns a design whose closed loop is stable on the
    model with ΔM ≥ 0.5, or refuses with ParameterError (never another exception)."""
    A = pmul(*[[1.0, -p] for p in a_roots])
    B = np.concatenate([np.zeros(delay + 1), gain * pmul(*[[1.0, -z] for z in b_roots])])
    authority = 10.0**log_authority
    if method == "rst":
        authority = min(authority, 3.0)  # below the Nyquist frequency π/Ts
    try:
        d = design(method, A, B, sample_time=1.0, authority=authority, p=20, m=3) if method == \
            "dmc" else design(method, A, B, sample_time=1.0, authority=authority)  # fmt: skip
    except ParameterError:
        return
    P = padd(pmul(A, d.S), pmul(B, d.R))
    assert np.max(np.abs(sorted_roots(P))) < 1.0
    assert d.modulus_margin >= 0.5
    assert margins(A, B, d.rst()).modulus_margin >= 0.5


def test_cli_noise_model_and_defaults(tmp_path, capsys):
    """The predicted variances use the model's C, error_variance and injection by default."""
    model = tmp_path / "m.json"
    model.write_text(json.dumps({"A": A_SIMUBF, "B": B_SIMUBF, "C": SIMUBF["C"],
                                 "error_variance": 0.05, "injection": "actuator",
                                 "sample_time": 1.0}))  # fmt: skip
    assert main(["design", str(model), "--method", "pid", "--lam", "6", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    d = design("pid", A_SIMUBF, B_SIMUBF, sample_time=1.0, authority=6.0, detune=False)
    pred = predict_performance(A_SIMUBF, B_SIMUBF, d.rst(), injection="actuator",
                               noise_variance=0.05, C=SIMUBF["C"])  # fmt: skip
    assert out["predicted"] == pred.as_dict()
    no_c = predict_performance(A_SIMUBF, B_SIMUBF, d.rst(), injection="actuator",
                               noise_variance=0.05)  # fmt: skip
    assert no_c.output_variance < pred.output_variance  # C = 1 + 1.6 q^-1 + 0.9 q^-2 amplifies
