"""The prefilter L(q) on the recursive prediction-error forms (issue 15: "Prefilter L(q) on
every prediction-error method"; Rivera, 000_fd42851cc57276d6.txt, "Choice of prefilter L(q)").

One streaming filter (clid_ros.core.prefilter) is pinned to ``scipy.signal.lfilter`` of the whole
signal (what the batch methods use), its per-sample step to its block step, and its gap rule to
its definition; the online identifier's estimate with a prefilter is pinned to the bare
estimator kernel run on lfilter-filtered data (an independent computation), and its per-message
path to its batch path on streams with gaps. Then the CLI and the node's settings.
"""

from __future__ import annotations

import itertools
import json
import math
import re
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from hypothesis import given
from hypothesis import strategies as st
from numpy.testing import assert_allclose
from scipy.signal import lfilter

from clid_ros import settings as cs
from clid_ros.core import pem
from clid_ros.core.closedloop import simulate
from clid_ros.core.errors import ParameterError
from clid_ros.core.estimators import MEASURED_INPUT, Estimator, EstimatorConfig
from clid_ros.core.identification import IdentifyRequest, run_identification
from clid_ros.core.online import OnlineIdentifier, OnlineSettings
from clid_ros.core.prefilter import (
    LoopPrefilter,
    StreamingFilter,
    check_prefilter,
    parse_prefilter,
)
from clid_ros.core.scenarios import build
from clid_ros.io.csvio import read_csv, write_csv

from .rosutil import clid_here
from .test_online import T, assert_same, batched, per_message

BAND = pem.butterworth_prefilter(2, 0.05, 0.5)
#: a band-pass (order 4), a low-pass, a FIR, and one with den[0] != 1 and len(num) < len(den)
PREFILTERS = [
    (BAND[0].tolist(), BAND[1].tolist()),
    tuple(c.tolist() for c in pem.butterworth_prefilter(3, 0.0, 0.3)),
    ([0.5, 0.5], [1.0]),
    ([1.0, -0.3], [2.0, -1.0, 0.3]),
]
#: the filtered numbers of the one-sample step, the block step and lfilter agree to this (they
#: run the same operations in the same order: in practice they are bit for bit equal)
EXACT = 1e-12

SETUP = build("simubf", seed=3, samples=1500)
DATA = simulate(SETUP)
CTRL = SETUP.predictor_controller


def stepped(f: StreamingFilter, x: np.ndarray) -> np.ndarray:
    return np.array([f.step(float(v)) for v in x])


# -- the filter ------------------------------------------------------------------------------


@pytest.mark.parametrize("prefilter", PREFILTERS)
def test_step_and_block_are_lfilter_of_the_whole_signal(prefilter: Any) -> None:
    x = np.random.default_rng(1).standard_normal(1500)
    whole = lfilter(prefilter[0], prefilter[1], x)
    assert_allclose(pem._prefiltered(x, x, prefilter)[0], whole, rtol=0, atol=EXACT)
    assert_allclose(stepped(StreamingFilter(prefilter), x), whole, rtol=0, atol=EXACT)
    f = StreamingFilter(prefilter)  # blocks of every size, mixed with single steps
    parts, k = [], 0
    for size in [1, 0, 7, 300, 1, 2, 64, 1125]:
        parts.append(f.block(x[k : k + size]) if size != 1 else np.array([f.step(x[k])]))
        k += size
    assert_allclose(np.concatenate(parts), whole, rtol=0, atol=EXACT)
    assert f.restarts == 0


def test_a_gap_restarts_the_filter_from_rest() -> None:
    """A non-finite sample: NaN out, then the filter runs from zero state (its transient
    again); ``restarts`` counts the finite samples that follow non-finite ones."""
    x = np.random.default_rng(2).standard_normal(1200)
    x[[300, 301, 900]] = [math.nan, math.inf, math.nan]
    num, den = PREFILTERS[0]
    f = StreamingFilter(PREFILTERS[0])
    out = f.block(x)
    assert (
        np.isnan(out[[300, 301, 900]]).all() and np.isfinite(np.delete(out, [300, 301, 900])).all()
    )
    for lo, hi in ((0, 300), (302, 900), (901, 1200)):
        assert_allclose(out[lo:hi], lfilter(num, den, x[lo:hi]), rtol=0, atol=EXACT)
    assert f.restarts == 2
    g = StreamingFilter(PREFILTERS[0])
    assert_allclose(stepped(g, x), out, rtol=0, atol=EXACT)
    assert g.restarts == 2 and np.array_equal(g.state, f.state)


def test_an_overflowing_output_is_a_gap() -> None:
    """``1/(1 − 0.999 q⁻¹)`` on 1e308: y(0) = 1e308, y(1) = inf → NaN, at rest, and so on."""
    x = np.full(6, 1e308)
    f = StreamingFilter(([1.0], [1.0, -0.999]))
    out = f.block(x)
    assert out[0::2].tolist() == [1e308] * 3 and np.isnan(out[1::2]).all()
    g = StreamingFilter(([1.0], [1.0, -0.999]))
    assert np.array_equal(stepped(g, x), out, equal_nan=True)
    assert f.restarts == g.restarts == 2


@pytest.mark.parametrize(("bad", "message"), [
    (([1.0], [1.0, -2.0]), "must be stable"),
    (([1.0], [0.0, 1.0]), "den[0] != 0"),
    (([0.0], [1.0]), "non-zero numerator"),
    (([1.0, math.nan], [1.0]), "finite"),
    (([], [1.0]), "non-empty"),
    ([1.0], "pair"),
])  # fmt: skip
def test_the_batch_methods_and_the_stream_check_l_alike(bad: Any, message: str) -> None:
    x = np.ones(20)
    for call in (lambda: check_prefilter(bad), lambda: pem._prefiltered(x, x, bad),
                 lambda: StreamingFilter(bad)):  # fmt: skip
        with pytest.raises(ParameterError, match=re.escape(message)) as exc:
            call()
        assert "\n" not in str(exc.value)


def test_the_text_form_is_parsed_once() -> None:
    assert parse_prefilter("") is None and parse_prefilter("  ") is None
    assert parse_prefilter("0.5,0.5/1") == ([0.5, 0.5], [1.0])
    num, den = pem.butterworth_prefilter(2, 0.05, 0.5)
    assert parse_prefilter("butter:2:0.05:0.5") == (num.tolist(), den.tolist())
    for text, message in [("1,2", "expected NUM/DEN"), ("a/1", "expected numbers"),
                          ("1/0,1", "DEN[0] != 0"), ("1/1,-2", "stable"),
                          ("butter:2:0.5:0.1", "band"), ("butter:2", "butter:ORDER")]:  # fmt: skip
        with pytest.raises(ParameterError, match=re.escape(message)) as exc:
            parse_prefilter(text, "prefilter")
        assert str(exc.value).startswith("prefilter: ") and "\n" not in str(exc.value)


# -- the online identifier -------------------------------------------------------------------


def online(alg: str, prefilter: Any, **kw: Any) -> OnlineIdentifier:
    return OnlineIdentifier(OnlineSettings(config=EstimatorConfig(alg, 2, 2, 0), controller=CTRL,
                                           prefilter=prefilter, **kw))  # fmt: skip


def feed(ident: OnlineIdentifier, ua: np.ndarray | None = None) -> None:
    stamps = np.arange(DATA.y.size, dtype=np.int64) * 1_000_000_000
    ident.add_samples(stamps, DATA.y, DATA.u, DATA.r, u_applied=ua)


@pytest.mark.parametrize("alg", MEASURED_INPUT)
def test_the_estimate_is_the_kernel_on_lfilter_filtered_data(alg: str) -> None:
    """Independent: ``L y``, ``L u`` (and ``L u_a``) by lfilter, then the bare estimator."""
    num, den = BAND
    ua = np.r_[0.0, DATA.u[:-1]] + 0.01 * np.random.default_rng(4).standard_normal(DATA.u.size)
    for applied in (None, ua):
        ident = online(alg, (num.tolist(), den.tolist()))
        feed(ident, applied)
        ref = Estimator(EstimatorConfig(alg, 2, 2, 0))
        ref.run(lfilter(num, den, DATA.y), DATA.r, lfilter(num, den, DATA.u),
                None if applied is None else lfilter(num, den, applied))  # fmt: skip
        assert_allclose(ident.estimator.theta, ref.theta, rtol=0, atol=EXACT, err_msg=alg)
        y, r, u, kept_ua = ident.history.snapshot()  # the history is the measured signals
        assert np.array_equal(y, DATA.y) and np.array_equal(u, DATA.u)
        assert np.array_equal(r, DATA.r)
        if applied is not None:
            assert np.array_equal(kept_ua, applied)


def test_after_the_integrator_transform() -> None:
    """With the integrator L filters ``Δy`` (``Δy(0) = 0``), the estimator's own output."""
    num, den = BAND
    ident = online("rls", (num.tolist(), den.tolist()), integrator=True)
    feed(ident)
    dy = np.r_[0.0, np.diff(DATA.y)]
    ref = Estimator(EstimatorConfig("rls", 2, 2, 0))
    ref.run(lfilter(num, den, dy), DATA.r, lfilter(num, den, DATA.u))
    assert_allclose(ident.estimator.theta, ref.theta, rtol=0, atol=EXACT)


def test_the_identity_prefilter_changes_nothing() -> None:
    """``L = 1`` gives the run without a prefilter bit for bit (``1.0 · x = x``)."""
    for alg in MEASURED_INPUT:
        a, b = online(alg, ([1.0], [1.0])), online(alg, None)
        feed(a)
        feed(b)
        assert np.array_equal(a.estimator.theta, b.estimator.theta), alg


def test_reset_restarts_the_filter() -> None:
    fresh = online("rels", PREFILTERS[0])
    feed(fresh)
    again = online("rels", PREFILTERS[0])
    feed(again)
    again.reset()
    feed(again)
    assert np.array_equal(fresh.estimator.theta, again.estimator.theta)


def test_the_cloe_family_takes_no_prefilter() -> None:
    for alg in ("cloe", "fcloe", "afcloe", "xcloe"):
        with pytest.raises(ParameterError, match="driven by r through the controller") as exc:
            online(alg, PREFILTERS[2])
        assert "\n" not in str(exc.value)
    with pytest.raises(ParameterError, match="stable"):
        online("rels", ([1.0], [1.0, 1.5]))


# -- property: per sample == block, random stable prefilters and gap patterns ---------------


@st.composite
def stable_prefilters(draw: st.DrawFn) -> tuple[list[float], list[float]]:
    """A random ``num/den``: real and complex-pair poles of modulus < 0.95, 1–5 coefficients
    of ``num``, ``den[0]`` not 1."""
    roots: list[complex] = []
    for _ in range(draw(st.integers(0, 2))):
        rad = draw(st.floats(0.0, 0.95))
        if draw(st.booleans()):
            roots.append(rad * (1 if draw(st.booleans()) else -1))
        else:
            ang = draw(st.floats(0.1, 3.0))
            roots += [rad * np.exp(1j * ang), rad * np.exp(-1j * ang)]
    scale = draw(st.sampled_from([1.0, 2.0, -0.5]))
    den = (scale * np.real(np.poly(roots))).tolist() if roots else [scale]
    num = draw(st.lists(st.floats(-2.0, 2.0), min_size=1, max_size=5))
    if not any(num):
        num[0] = 1.0
    return num, den


@pytest.mark.property
@given(prefilter=stable_prefilters(), data=st.data())
def test_the_filter_per_sample_equals_blocks(prefilter: Any, data: Any) -> None:
    n = data.draw(st.integers(1, 300))
    x = np.random.default_rng(data.draw(st.integers(0, 2**32 - 1))).standard_normal(n)
    bad = data.draw(st.lists(st.integers(0, n - 1), max_size=8))
    x[bad] = math.nan
    one = StreamingFilter(prefilter)
    per = stepped(one, x)
    many = StreamingFilter(prefilter)
    cuts = sorted(set(data.draw(st.lists(st.integers(0, n), max_size=6))) | {0, n})
    blocks = np.concatenate([many.block(x[a:b]) for a, b in itertools.pairwise(cuts)])
    assert np.array_equal(np.isnan(per), np.isnan(blocks))
    assert_allclose(blocks, per, rtol=0, atol=EXACT)
    assert one.restarts == many.restarts
    first_gap = min(bad) if bad else n  # up to it: lfilter of the signal from zero state
    if first_gap:
        whole = lfilter(prefilter[0], prefilter[1], x[:first_gap])
        assert_allclose(per[:first_gap], whole, rtol=0, atol=EXACT)


def _messages(n: int, skip: set[int], nan_y: set[int], no_ua: set[int]) -> list[Any]:
    """A loop stream: y messages carry the applied input ``u(k−1)`` (some not), instants in
    ``skip`` are missing (a gap), ``nan_y`` have a NaN measurement."""
    out = []
    for k in range(n):
        if k in skip:
            continue
        y = {"y": math.nan if k in nan_y else float(DATA.y[k])}
        if k not in no_ua and k > 0:
            y["u_applied"] = float(DATA.u[k - 1])
        out.append(("y", k * T, y))
        out.append(("u", k * T, {"u": float(DATA.u[k]), "r": float(DATA.r[k]), "x": 0.0}))
    return out


@pytest.mark.property
@given(prefilter=stable_prefilters(), alg=st.sampled_from(MEASURED_INPUT), data=st.data())
def test_the_identifier_per_message_equals_batches_with_gaps(
    prefilter: Any, alg: str, data: Any
) -> None:
    n = data.draw(st.integers(20, 80))
    idx = st.sets(st.integers(1, n - 1), max_size=6)
    messages = _messages(n, data.draw(idx), data.draw(idx), data.draw(idx))
    cuts = data.draw(st.lists(st.integers(0, 2 * n), max_size=5))
    kw = {"config": EstimatorConfig(alg, 2, 2, 0), "prefilter": prefilter,
          "validate_every": data.draw(st.sampled_from([0, 25])),
          "integrator": data.draw(st.booleans()) and alg == "rls"}  # fmt: skip
    a, b = per_message(messages, **kw), batched(messages, cuts, **kw)
    assert_same(a, b)
    assert a[0].prefilter is not None and b[0].prefilter is not None
    assert a[0].prefilter.restarts == b[0].prefilter.restarts


def test_the_loop_prefilter_leaves_an_unknown_applied_input_unknown() -> None:
    pf = LoopPrefilter(PREFILTERS[0])
    out = pf.block(np.ones(5), np.ones(5), np.full(5, math.nan))
    assert np.isfinite(out[0]).all() and np.isnan(out[2]).all() and pf.restarts == 0


# -- the command line and the node's settings -------------------------------------------------


@pytest.fixture(scope="module")
def csv_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("prefilter") / "simubf.csv"
    write_csv(path, DATA)
    return path


def test_clid_identify_takes_the_prefilter_for_the_recursive_forms(csv_file: Path) -> None:
    """The same OnlineIdentifier path: ``clid identify --algorithm rels --prefilter`` is
    run_identification with the parsed prefilter; the JSON holds it as the batch methods do."""
    text = "butter:2:0.05:0.5"
    res = json.loads(clid_here("identify", str(csv_file), "--scenario", "simubf", "--algorithm",
                          "rels", "--prefilter", text, "--json").stdout)  # fmt: skip
    spec = parse_prefilter(text)
    assert spec is not None
    assert res["prefilter"] == {"num": spec[0], "den": spec[1]}
    assert res["prefilter_restarts"] == 0
    cfg = cs.estimator_config(cs.from_params(cs.EstimatorSettings, {"algorithm": "rels"}),
                              SETUP.model)  # fmt: skip
    _, _, core = run_identification(read_csv(csv_file), IdentifyRequest(
        config=cfg, controller=CTRL, injection="setpoint", prefilter=spec))  # fmt: skip
    assert_allclose(res["theta"], core["theta"], rtol=0, atol=EXACT)
    _, _, plain = run_identification(read_csv(csv_file), IdentifyRequest(
        config=cfg, controller=CTRL, injection="setpoint"))  # fmt: skip
    assert "prefilter" not in plain and plain["theta"] != core["theta"]


@pytest.mark.parametrize(("args", "message"), [
    (["--algorithm", "afcloe", "--prefilter", "0.5,0.5/1"], "driven by r through the controller"),
    (["--algorithm", "rels", "--prefilter", "0.5,0.5/1", "--sweep", "na=1:2"], "not for --sweep"),
    (["--algorithm", "roe", "--prefilter", "1/1,-2"], "stable"),
    (["--algorithm", "rels", "--nd", "2", "--sweep", "na=1:2"], "are for the direct methods"),
])  # fmt: skip
def test_refusals_are_one_line(csv_file: Path, args: list[str], message: str) -> None:
    proc = clid_here("identify", str(csv_file), "--scenario", "simubf", *args, check=False)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert len(lines) <= 2 and message in lines[-1], proc.stderr


def test_the_node_parameter_parses_from_a_params_file(tmp_path: Path) -> None:
    doc = {"estimator": {"ros__parameters": {"algorithm": "rml",
                                             "prefilter": "butter:2:0.05:0.5"}}}  # fmt: skip
    path = tmp_path / "params.yaml"
    path.write_text(yaml.safe_dump(doc))
    p = yaml.safe_load(path.read_text())["estimator"]["ros__parameters"]
    s = cs.from_params(cs.EstimatorSettings, p)
    assert s.prefilter_spec() == parse_prefilter("butter:2:0.05:0.5")
    assert cs.from_params(cs.EstimatorSettings, {}).prefilter_spec() is None
    _, spec = cs.spec_of(cs.EstimatorSettings, "prefilter")
    for bad in ("1/1,-2", "butter:2:0.5:0.1", "nonsense"):
        with pytest.raises(ParameterError, match=r"^prefilter: ") as exc:
            cs.from_params(cs.EstimatorSettings, {"algorithm": "rels", "prefilter": bad})
        assert "\n" not in str(exc.value)
        reason = spec.check(bad)  # what the node's declaration refuses at start (exit 2)
        assert reason is not None and reason.startswith("prefilter: ")
    cloe = cs.from_params(cs.EstimatorSettings, {"algorithm": "afcloe", "prefilter": "1/1"})
    with pytest.raises(cs.SettingError, match="driven by r") as err:
        cloe.prefilter_spec()
    assert err.value.setting.name == "prefilter"
