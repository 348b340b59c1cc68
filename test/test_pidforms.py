"""PID forms → RST (``clid_ros.core.pidforms``) and ``clid rst``.

Reference: each form's difference equation written out here as a plain loop (independently of
the module's polynomial algebra), run on random ``r``, ``y``; the RST law ``S u = T r − R y``
(``RSTController``, the project's direct-form realisation) must give the same ``u`` sample for
sample, to ``1e-12`` relative to the largest ``|u|``.
"""

from __future__ import annotations

import json
import math
import shlex
import subprocess
import sys
from typing import Any

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from clid_ros import cli
from clid_ros.core.controllers import PID, RSTController
from clid_ros.core.errors import ParameterError
from clid_ros.core.pidforms import FORMS, PidForm, pid_rst
from clid_ros.core.poly import RST

TOL = 1e-12


def reference_pid(
    form: str,
    r: np.ndarray,
    y: np.ndarray,
    *,
    kp: float,
    ki: float,
    kd: float,
    tf: float,
    dt: float,
    derivative_on: str,
) -> np.ndarray:
    """The form's own difference equation (parallel gains), zero initial conditions."""
    integral = 0.0  # I(k-1)
    dterm = 0.0  # D(k-1)
    e_prev = 0.0
    ed_prev = 0.0
    u = np.empty(r.size)
    for k in range(r.size):
        e = r[k] - y[k]
        ed = e if derivative_on == "error" else -y[k]
        if form == "control_toolbox":  # command first, then i_term_ += dt*ki*e
            u[k] = kp * e + integral + kd * (ed - ed_prev) / dt
            integral += ki * dt * e
        elif form == "control_toolbox_legacy":  # i_term_ += ki*dt*e first, then command
            integral += ki * dt * e
            u[k] = kp * e + integral + kd * (ed - ed_prev) / dt
        else:  # parallel_tustin (ideal after conversion)
            integral += ki * dt * (e + e_prev) / 2.0
            if tf > 0.0:
                dterm = ((2 * tf - dt) * dterm + 2 * kd * (ed - ed_prev)) / (2 * tf + dt)
            else:
                dterm = kd * (ed - ed_prev) / dt
            u[k] = kp * e + integral + dterm
        e_prev, ed_prev = e, ed
    return u


def rst_run(rst: RST, r: np.ndarray, y: np.ndarray) -> np.ndarray:
    return RSTController(rst, allow_unstable=True).run(y, r)


def signals(seed: int, n: int = 400) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    return rng.standard_normal(n), rng.standard_normal(n)


def assert_same(u_rst: np.ndarray, u_ref: np.ndarray) -> None:
    scale = max(1.0, float(np.max(np.abs(u_ref))))
    err = float(np.max(np.abs(u_rst - u_ref)))
    assert err <= TOL * scale, f"max |u_rst - u_ref| = {err:.3g} (scale {scale:.3g})"


PARALLEL = {"kp": 2.5, "ki": 1.7, "kd": 0.08}


@pytest.mark.parametrize("derivative_on", ["error", "measurement"])
@pytest.mark.parametrize(
    ("form", "tf"),
    [
        ("control_toolbox", 0.0),
        ("control_toolbox_legacy", 0.0),
        ("parallel_tustin", 0.0),
        ("parallel_tustin", 0.03),
    ],
)
def test_rst_equals_difference_equation(form: str, tf: float, derivative_on: str) -> None:
    dt = 0.01
    r, y = signals(1)
    rst = pid_rst(form, sample_time=dt, derivative_on=derivative_on, tf=tf, **PARALLEL)
    u_ref = reference_pid(form, r, y, tf=tf, dt=dt, derivative_on=derivative_on, **PARALLEL)
    assert_same(rst_run(rst, r, y), u_ref)
    assert rst.S[0] == 1.0
    assert abs(float(np.sum(rst.S))) < 1e-15  # the integrator is in S
    if derivative_on == "error":
        np.testing.assert_array_equal(rst.T, rst.R)


@pytest.mark.parametrize("derivative_on", ["error", "measurement"])
@pytest.mark.parametrize("tf", [0.0, 0.02])
def test_ideal_equals_its_difference_equation(tf: float, derivative_on: str) -> None:
    dt, kp, ti, td = 0.005, 3.0, 0.4, 0.05
    r, y = signals(2)
    rst = pid_rst("ideal", sample_time=dt, derivative_on=derivative_on, kp=kp, ti=ti, td=td, tf=tf)
    u_ref = reference_pid("parallel_tustin", r, y, kp=kp, ki=kp / ti, kd=kp * td, tf=tf, dt=dt,
                          derivative_on=derivative_on)  # fmt: skip
    assert_same(rst_run(rst, r, y), u_ref)


def test_ideal_without_ti_has_no_integrator() -> None:
    rst = pid_rst("ideal", sample_time=0.01, kp=2.0, td=0.1, tf=0.05)
    assert abs(float(np.sum(rst.S))) > 0.1
    r, y = signals(3)
    u_ref = reference_pid("parallel_tustin", r, y, kp=2.0, ki=0.0, kd=0.2, tf=0.05, dt=0.01,
                          derivative_on="error")  # fmt: skip
    assert_same(rst_run(rst, r, y), u_ref)


@pytest.mark.parametrize("derivative_on", ["error", "measurement"])
def test_legacy_form_is_the_backward_euler_pid(derivative_on: str) -> None:
    """control_toolbox_legacy reuses controllers.PID (tf = 0): its step loop agrees too."""
    dt = 0.02
    r, y = signals(4)
    c = 1.0 if derivative_on == "error" else 0.0
    u_pid = PID(sample_time=dt, c=c, **PARALLEL).run(y, r)
    u_ref = reference_pid("control_toolbox_legacy", r, y, tf=0.0, dt=dt,
                          derivative_on=derivative_on, **PARALLEL)  # fmt: skip
    assert_same(u_pid, u_ref)


def test_known_coefficients_control_toolbox() -> None:
    """Closed form: R = kp Δ + ki dt q⁻¹ + kd/dt Δ², S = Δ (kp=2, ki=1, kd=0.1, dt=0.01)."""
    rst = pid_rst("control_toolbox", sample_time=0.01, kp=2.0, ki=1.0, kd=0.1)
    np.testing.assert_allclose(rst.R, [2 + 10, -2 + 0.01 - 20, 10], rtol=1e-14)
    np.testing.assert_array_equal(rst.S, [1.0, -1.0])
    m = pid_rst("control_toolbox", sample_time=0.01, kp=2.0, ki=1.0, kd=0.1,
                derivative_on="measurement")  # fmt: skip
    np.testing.assert_allclose(m.T, [2.0, -2.0 + 0.01], rtol=1e-14)


@pytest.mark.parametrize(
    ("form", "kwargs", "names"),
    [
        ("control_toolbox", {"sample_time": -0.01, "kp": 1.0}, "sample_time"),
        ("control_toolbox", {"sample_time": 0.0, "kp": 1.0}, "sample_time"),
        ("parallel_tustin", {"sample_time": math.nan, "kp": 1.0}, "sample_time"),
        ("control_toolbox", {"sample_time": 0.01, "kp": math.nan}, "kp"),
        ("parallel_tustin", {"sample_time": 0.01, "kp": 1.0, "ki": math.inf}, "ki"),
        ("parallel_tustin", {"sample_time": 0.01, "kp": 1.0, "kd": "x"}, "kd"),
        ("parallel_tustin", {"sample_time": 0.01, "kp": 1.0, "tf": -1.0}, "tf"),
        ("control_toolbox", {"sample_time": 0.01, "kp": 1.0, "tf": 0.1}, "tf"),
        ("pid_typo", {"sample_time": 0.01, "kp": 1.0}, "form"),
        ("ideal", {"sample_time": 0.01, "kp": 1.0, "ti": 0.0}, "ti"),
        ("ideal", {"sample_time": 0.01, "kp": 1.0, "ti": -2.0}, "ti"),
        ("ideal", {"sample_time": 0.01, "kp": 1.0, "ki": 2.0}, "ki"),
        ("ideal", {"sample_time": 0.01, "kp": 0.0, "ti": 1.0}, "kp"),
        ("control_toolbox", {"sample_time": 0.01, "kp": 1.0, "ti": 1.0}, "ti"),
        ("control_toolbox", {"sample_time": 0.01}, "kp, ki and kd"),
        ("control_toolbox", {"sample_time": 0.01, "kp": 1.0, "ki": -1.0}, "kp and ki"),
        ("control_toolbox", {"sample_time": 1e-300, "kp": 1.0, "kd": 1e10}, "kd/dt"),
        (
            "control_toolbox",
            {"sample_time": 0.01, "kp": 1.0, "derivative_on": "y"},
            "derivative_on",
        ),
    ],
)
def test_bad_input_one_line_error_naming_it(form: str, kwargs: dict[str, Any], names: str) -> None:
    with pytest.raises(ParameterError) as info:
        PidForm.of(form, **kwargs)
    msg = str(info.value)
    assert "\n" not in msg
    assert msg.startswith(names) or f" {names}" in msg, msg


gain = st.floats(min_value=1e-3, max_value=50.0)


@pytest.mark.property
@given(
    form=st.sampled_from([f for f in FORMS if f != "ideal"]),
    kp=gain,
    ki=st.one_of(st.just(0.0), gain),
    kd=st.one_of(st.just(0.0), st.floats(min_value=1e-4, max_value=1.0)),
    tf=st.one_of(st.just(0.0), st.floats(min_value=1e-4, max_value=1.0)),
    dt=st.floats(min_value=1e-3, max_value=0.5),
    derivative_on=st.sampled_from(["error", "measurement"]),
    sign=st.sampled_from([1.0, -1.0]),
    seed=st.integers(0, 2**16),
)
def test_property_rst_equals_difference_equation(
    form: str, kp: float, ki: float, kd: float, tf: float, dt: float, derivative_on: str,
    sign: float, seed: int,
) -> None:  # fmt: skip
    if form.startswith("control_toolbox"):
        tf = 0.0
    gains = {"kp": sign * kp, "ki": sign * ki, "kd": sign * kd, "tf": tf}
    r, y = signals(seed, 120)
    rst = pid_rst(form, sample_time=dt, derivative_on=derivative_on, **gains)
    u_ref = reference_pid(form, r, y, dt=dt, derivative_on=derivative_on, **gains)
    assert_same(rst_run(rst, r, y), u_ref)


# -- clid rst --------------------------------------------------------------------------------


def run_cli(*argv: str, capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    code = cli.main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


@pytest.mark.parametrize("derivative_on", ["error", "measurement"])
def test_cli_rst_prints_flags_identify_parses(
    derivative_on: str, capsys: pytest.CaptureFixture[str]
) -> None:
    """The printed ``--R= --S= --T=`` given to ``clid identify`` give the core's RST exactly
    (negative gains: a leading minus sign must not read as a flag)."""
    code, out, _ = run_cli("rst", "--pid", "kp=-2,ki=-1.3,kd=-0.07,tf=0.02", "--form",
                           "parallel_tustin", "--sample-time", "0.01", "--derivative-on",
                           derivative_on, capsys=capsys)  # fmt: skip
    assert code == 0
    expected = pid_rst("parallel_tustin", sample_time=0.01, derivative_on=derivative_on,
                       kp=-2, ki=-1.3, kd=-0.07, tf=0.02)  # fmt: skip
    parser, _ = cli.build_parser()
    args = parser.parse_args(["identify", "data.csv", *shlex.split(out)])
    rst, _ = cli.resolve_controller(args, "setpoint")
    for name in "RST":
        np.testing.assert_array_equal(getattr(rst, name), getattr(expected, name))


def test_cli_rst_json(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = run_cli("rst", "--pid", "kp=2,ti=0.5,td=0.05", "--form", "ideal",
                           "--sample-time", "0.01", "--json", capsys=capsys)  # fmt: skip
    assert code == 0
    d = json.loads(out)
    expected = pid_rst("ideal", sample_time=0.01, kp=2, ti=0.5, td=0.05)
    assert d["form"] == "ideal" and d["sample_time"] == 0.01
    assert d["R"] == expected.R.tolist()
    assert d["S"] == expected.S.tolist()
    assert d["T"] == expected.T.tolist()
    assert d["gains"]["ki"] == pytest.approx(4.0, rel=1e-15)


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["--pid", "kp=1,kx=2", "--form", "control_toolbox", "--sample-time", "0.01"], "--pid"),
        (["--pid", "kp=one", "--form", "control_toolbox", "--sample-time", "0.01"], "kp"),
        (["--pid", "kp=1,kp=2", "--form", "control_toolbox", "--sample-time", "0.01"], "twice"),
        (["--pid", "kp=1", "--form", "pidx", "--sample-time", "0.01"], "--form"),
        (["--pid", "kp=1", "--form", "ideal", "--sample-time", "-0.01"], "--sample-time"),
        (["--pid", "kp=1,ti=0", "--form", "ideal", "--sample-time", "0.01"], "ti"),
        (["--pid", "kp=1,ki=1", "--form", "ideal", "--sample-time", "0.01"], "ki"),
        (["--pid", "kp=1", "--form", "control_toolbox"], "--sample-time"),
    ],
)
def test_cli_rst_bad_flags_one_line(
    argv: list[str], needle: str, capsys: pytest.CaptureFixture[str]
) -> None:
    try:
        code, _, err = run_cli("rst", *argv, capsys=capsys)
    except SystemExit as exc:  # argparse usage errors exit from the parser
        code = int(exc.code or 0)
        err = capsys.readouterr().err
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("clid rst: error:"), err
    assert needle in lines[0], err


def test_cli_rst_process() -> None:
    """As a user runs it: a real process, exit 0, one line on stdout."""
    proc = subprocess.run(
        [sys.executable, "-m", "clid_ros.cli", "rst", "--pid", "kp=2,ki=1,kd=0.1",
         "--form", "control_toolbox", "--sample-time", "0.01"],
        capture_output=True, text=True, timeout=120, check=False,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    flags = dict(item.split("=", 1) for item in proc.stdout.split())
    assert sorted(flags) == ["--R", "--S", "--T"]
    # closed form: R = kp Δ + ki dt q⁻¹ + kd/dt Δ², S = Δ, T = R
    r_closed = [2 + 10, -2 + 0.01 - 20, 10]
    np.testing.assert_allclose([float(c) for c in flags["--R"].split(",")], r_closed, rtol=1e-14)
    assert [float(c) for c in flags["--S"].split(",")] == [1.0, -1.0]
    assert flags["--T"] == flags["--R"]


@pytest.mark.property
@given(
    kp=st.floats(min_value=-50.0, max_value=50.0).filter(lambda v: abs(v) > 1e-3),
    ti=st.one_of(st.just(math.inf), st.floats(min_value=1e-2, max_value=100.0)),
    td=st.one_of(st.just(0.0), st.floats(min_value=1e-4, max_value=1.0)),
    tf=st.one_of(st.just(0.0), st.floats(min_value=1e-4, max_value=1.0)),
    dt=st.floats(min_value=1e-3, max_value=0.5),
    derivative_on=st.sampled_from(["error", "measurement"]),
    seed=st.integers(0, 2**16),
)
def test_property_ideal_is_parallel_tustin_of_its_gains(
    kp: float, ti: float, td: float, tf: float, dt: float, derivative_on: str, seed: int
) -> None:
    r, y = signals(seed, 120)
    rst = pid_rst("ideal", sample_time=dt, derivative_on=derivative_on, kp=kp, ti=ti, td=td,
                  tf=tf)  # fmt: skip
    ki = 0.0 if math.isinf(ti) else kp / ti
    u_ref = reference_pid("parallel_tustin", r, y, kp=kp, ki=ki, kd=kp * td, tf=tf, dt=dt,
                          derivative_on=derivative_on)  # fmt: skip
    assert_same(rst_run(rst, r, y), u_ref)
