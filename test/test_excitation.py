"""Excitation signals: defining properties of m-sequences and multisines, Rivera's seed example."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

from clid_ros.core.errors import ParameterError
from clid_ros.core.excitation import (
    Excitation,
    Multisine,
    Prbs,
    make_excitation,
    rivera_prbs_design,
    schroeder_phases,
)


def smallest_period(x: np.ndarray) -> int:
    """Smallest p > 0 with x[t + p] == x[t] for all t, on a record of at least two periods."""
    for p in range(1, x.size // 2 + 1):
        if np.array_equal(x[p:], x[:-p]):
            return p
    raise AssertionError("no period found in the record")


# --------------------------------------------------------------------------- PRBS
@pytest.mark.parametrize("divider", [1, 3])
@pytest.mark.parametrize("registers", range(2, 17))
def test_prbs_period_is_divider_times_2n_minus_1(registers: int, divider: int) -> None:
    expected = divider * (2**registers - 1)
    sig = Prbs(registers=registers, divider=divider)
    assert sig.period_samples == expected
    if registers <= 12:  # brute-force search for the smallest period
        x = sig.generate(2 * expected + divider)
        assert smallest_period(x) == expected
    else:  # periodic with the expected period and not with any proper divisor of it
        x = sig.generate(2 * expected)
        assert_array_equal(x[expected:], x[:expected], err_msg="not periodic")
        for q in range(1, expected):
            if expected % q == 0:
                assert not np.array_equal(x[q : q + expected], x[:expected]), f"period {q}"


@pytest.mark.parametrize("registers", range(2, 17))
def test_prbs_balance_one_more_plus_than_minus(registers: int) -> None:
    a = 0.7
    x = Prbs(registers=registers, amplitude=a, offset=2.0).generate(2**registers - 1)
    plus = int(np.sum(np.isclose(x, 2.0 + a)))
    minus = int(np.sum(np.isclose(x, 2.0 - a)))
    assert plus + minus == x.size, "values other than offset ± amplitude"
    assert plus == minus + 1 == 2 ** (registers - 1)
    assert_allclose(np.mean(x), 2.0 + a / (2**registers - 1), rtol=1e-12)


@pytest.mark.parametrize("registers", [2, 3, 5, 8, 11])
def test_prbs_circular_autocorrelation_is_two_valued(registers: int) -> None:
    n = 2**registers - 1
    x = Prbs(registers=registers, state=[1, 0] + [1] * (registers - 2)).generate(n)
    r = np.array([np.dot(x, np.roll(x, k)) for k in range(n)])
    expected = np.full(n, -1.0)
    expected[0] = n
    assert_allclose(r, expected, atol=1e-9, err_msg="R(0)=N, R(k≠0)=-1 expected")


def test_prbs_bits_are_max_len_seq_with_documented_mapping() -> None:
    # the first period with p = 1 is scipy's documented example sequence for nbits = 4
    doc = np.array([1, 1, 1, 1, 0, 1, 0, 1, 1, 0, 0, 1, 0, 0, 0])
    x = Prbs(registers=4, amplitude=2.0).generate(15)
    assert_array_equal(x, np.where(doc == 1, 2.0, -2.0))
    held = Prbs(registers=4, divider=3, amplitude=2.0).generate(45)
    assert_array_equal(held, np.repeat(np.where(doc == 1, 2.0, -2.0), 3))


def test_prbs_integer_seed_reads_msb_first() -> None:
    a = Prbs(registers=5, state=0b10110).generate(100)
    b = Prbs(registers=5, state=[1, 0, 1, 1, 0]).generate(100)
    assert_array_equal(a, b)
    assert_array_equal(Prbs(registers=5, state=31).generate(40), Prbs(registers=5).generate(40))
    assert not np.array_equal(a, Prbs(registers=5).generate(100))


@pytest.mark.parametrize(
    ("make", "chunk"),
    [
        (lambda: Prbs(registers=7, divider=3, amplitude=1.5, offset=0.2, state=37), 7),
        (lambda: Prbs(registers=3, divider=1), 5),
        (lambda: Prbs(registers=10, divider=2), 1500),
        (lambda: Multisine(period=64, harmonics="odd", amplitude=2.0, offset=-1.0), 7),
    ],
)
def test_chunked_equals_one_shot_equals_per_sample(make: object, chunk: int) -> None:
    total = 1000 if chunk < 1000 else 5000
    one_shot = make().generate(total)  # type: ignore[operator]
    sig = make()  # type: ignore[operator]
    chunks = []
    done = 0
    while done < total:
        m = min(chunk, total - done)
        chunks.append(sig.generate(m))
        done += m
    assert_array_equal(np.concatenate(chunks), one_shot, err_msg="chunked != one-shot")
    stepper = make()  # type: ignore[operator]
    per_sample = np.array([stepper.next() for _ in range(total)])
    assert_array_equal(per_sample, one_shot, err_msg="per-sample != one-shot")
    direct = make()  # type: ignore[operator]
    ks = [0, 1, 2, 6, 7, 99, 500, total - 1, 10 * total + 3]
    long = make().generate(10 * total + 4)  # type: ignore[operator]
    assert_array_equal([direct.value_at(k) for k in ks], long[ks], err_msg="value_at")


def test_seek_restarts_at_sample_index() -> None:
    ref = Prbs(registers=6, divider=4, state=5).generate(3000)
    sig = Prbs(registers=6, divider=4, state=5)
    sig.generate(10)
    sig.seek(1234)
    assert sig.sample_index == 1234
    assert_array_equal(sig.generate(500), ref[1234:1734])
    sig.reset()
    assert_array_equal(sig.generate(20), ref[:20])


def test_disabled_keeps_advancing_and_amplitude_changes_between_samples() -> None:
    ref = Prbs(registers=5, divider=2, offset=0.5).generate(300)
    sig = Prbs(registers=5, divider=2, offset=0.5)
    a = sig.generate(100)
    sig.enabled = False
    b = sig.generate(100)
    sig.enabled = True
    sig.amplitude = 3.0
    c = sig.generate(100)
    assert_array_equal(a, ref[:100])
    assert_array_equal(b, np.full(100, 0.5), err_msg="disabled output must be the offset")
    assert_allclose(c, 0.5 + 3.0 * (ref[200:] - 0.5), rtol=0, atol=1e-15)
    with pytest.raises(ParameterError, match="amplitude"):
        sig.amplitude = 0.0
    with pytest.raises(ParameterError, match="enabled"):
        sig.enabled = 1  # type: ignore[assignment]


# --------------------------------------------------------------------------- Rivera
def test_rivera_design_reproduces_seed_example() -> None:
    # Rivera, 000_fd42851cc57276d6.txt, "Example 1"/"Example 2": T_sw = 1.4 min, n_r = 4, 21-minute
    # cycle, T = 0.1
    d = rivera_prbs_design(1.05, 1.05, 2.0, 3.0, 0.1)
    assert d.switching_time == 1.4
    assert d.divider == 14
    assert d.registers == 4
    assert d.length == 15
    assert d.cycle_time == 21.0
    assert d.cycle_samples == 210
    assert_allclose(d.switching_time_bound, 1.47, rtol=1e-12)
    assert_allclose(d.length_bound, 2 * np.pi * 3 * 1.05 / 1.4, rtol=1e-12)
    assert 14.1 < d.length_bound < 14.2
    sig = d.make_prbs(amplitude=1.5)
    assert sig.period_samples == 210
    x = sig.generate(420)
    assert smallest_period(x) == 210


def test_rivera_design_float_rounding_at_exact_multiple() -> None:
    # bound = 2.8*1.0/2 = 1.4 exactly on paper; 1.4/0.1 is 13.999999999999998 in floats
    d = rivera_prbs_design(1.0, 1.0, 2.0, 1.0, 0.1)
    assert d.divider == 14
    assert d.switching_time == 1.4


def test_rivera_design_rejects_too_slow_sampling() -> None:
    with pytest.raises(ParameterError, match="sample_time"):
        rivera_prbs_design(0.01, 0.01, 3.0, 1.0, 0.1)


@pytest.mark.parametrize(
    ("args", "name"),
    [
        ((0.0, 1.0, 2.0, 3.0, 0.1), "tau_dom_low"),
        ((1.0, float("nan"), 2.0, 3.0, 0.1), "tau_dom_high"),
        ((2.0, 1.0, 2.0, 3.0, 0.1), "tau_dom_low must not exceed"),
        ((1.0, 1.0, float("inf"), 3.0, 0.1), "alpha_s"),
        ((1.0, 1.0, 2.0, -3.0, 0.1), "beta_s"),
        ((1.0, 1.0, 2.0, 3.0, True), "sample_time"),
        ((1.0, 1e9, 2.0, 3.0, 0.1), "registers"),
    ],
)
def test_rivera_design_bad_settings(args: tuple[float, ...], name: str) -> None:
    with pytest.raises(ParameterError, match=name):
        rivera_prbs_design(*args)


# --------------------------------------------------------------------------- multisine
def test_multisine_matches_documented_equation() -> None:
    period, harmonics = 50, [2, 3, 7, 11]
    sig = Multisine(period=period, harmonics=harmonics, amplitude=1.3, offset=0.4)
    t = np.arange(period)
    i = np.arange(1, 5)
    phases = -np.pi * i * (i - 1) / 4
    raw = sum(
        np.cos(2 * np.pi * h * t / period + ph) for h, ph in zip(harmonics, phases, strict=True)
    )
    expected = 0.4 + 1.3 * raw / np.max(np.abs(raw))
    assert_allclose(sig.generate(period), expected, rtol=0, atol=1e-13)
    assert_allclose(sig.phases, phases, rtol=0, atol=1e-15)


@pytest.mark.parametrize(
    ("harmonics", "k_max", "expected"),
    [
        ("all", 20, list(range(1, 21))),
        ("odd", 20, list(range(1, 21, 2))),
        ("odd-odd", 41, [1, 5, 9, 13, 17, 21, 25, 29, 33, 37, 41]),
        ([3, 17, 8], None, [3, 8, 17]),
    ],
)
def test_multisine_power_only_at_selected_harmonics(
    harmonics: str | list[int], k_max: int | None, expected: list[int]
) -> None:
    period = 128
    sig = Multisine(period=period, harmonics=harmonics, k_max=k_max, amplitude=2.5, offset=1.0)
    x = sig.generate(period)
    power = np.abs(np.fft.rfft(x - 1.0)) ** 2
    excited = np.flatnonzero(power > 1e-20 * power.max())
    assert_array_equal(excited, expected, err_msg="excited FFT bins")
    # equal amplitudes on the excited lines
    assert_allclose(power[expected], power[expected[0]], rtol=1e-9)
    assert_allclose(np.max(np.abs(x - 1.0)), 2.5, rtol=1e-12, err_msg="peak != amplitude")


def test_odd_odd_grid_is_one_mod_four() -> None:
    sig = Multisine(period=1000, harmonics="odd-odd")
    h = sig.harmonics
    assert np.all(h % 4 == 1)
    assert h[0] == 1 and h[-1] == 497  # largest 4m+1 below 500
    assert h.size == 125


def test_default_k_max_is_below_nyquist() -> None:
    assert Multisine(period=10).harmonics.tolist() == [1, 2, 3, 4]
    assert Multisine(period=11).harmonics.tolist() == [1, 2, 3, 4, 5]


@pytest.mark.parametrize("grid", ["all", "odd", "odd-odd"])
@pytest.mark.parametrize("n_harmonics", [10, 25, 60])
def test_schroeder_crest_factor_beats_zero_phase(grid: str, n_harmonics: int) -> None:
    step = {"all": 1, "odd": 2, "odd-odd": 4}[grid]
    k_max = 1 + step * (n_harmonics - 1)
    period = 4 * k_max + 16
    sig = Multisine(period=period, harmonics=grid, k_max=k_max)
    assert sig.harmonics.size == n_harmonics
    x = sig.generate(period)
    crest = np.max(np.abs(x)) / np.sqrt(np.mean(x**2))
    assert_allclose(sig.crest_factor, crest, rtol=1e-12)
    # zero phases: peak K at t = 0, RMS sqrt(K/2) -> crest sqrt(2K)
    t = np.arange(period)
    zero = np.sum(np.cos(2 * np.pi * np.outer(sig.harmonics, t) / period), axis=0)
    zero_crest = np.max(np.abs(zero)) / np.sqrt(np.mean(zero**2))
    assert_allclose(zero_crest, np.sqrt(2 * n_harmonics), rtol=1e-12)
    assert crest < zero_crest / 2, f"Schroeder crest {crest} vs zero-phase {zero_crest}"


def test_schroeder_phase_formula() -> None:
    assert_allclose(schroeder_phases(1), [0.0], atol=0)
    assert_allclose(schroeder_phases(3), [0.0, -2 * np.pi / 3, -2 * np.pi], rtol=1e-15)


def test_multisine_periodic_exactly() -> None:
    sig = Multisine(period=97, harmonics="odd", k_max=31, amplitude=0.8)
    x = sig.generate(97 * 5)
    assert smallest_period(x) == 97
    assert sig.period_samples == 97


# --------------------------------------------------------------------------- factory, validation
def test_make_excitation_builds_both_kinds() -> None:
    p = make_excitation("prbs", registers=4, divider=14, amplitude=1.5)
    m = make_excitation("multisine", period=64, harmonics="odd")
    assert isinstance(p, Prbs) and isinstance(p, Excitation)
    assert isinstance(m, Multisine) and isinstance(m, Excitation)
    assert p.period_samples == 210 and m.period_samples == 64


@pytest.mark.parametrize(
    ("kind", "settings", "match"),
    [
        ("chirp", {}, "kind"),
        ("prbs", {"registers": 4, "bogus": 1}, "bogus"),
        ("prbs", {}, "registers"),
        ("multisine", {"harmonics": "odd"}, "period"),
        ("prbs", {"registers": 1}, r"registers must be an integer in 2\.\.32, got 1"),
        ("prbs", {"registers": 33}, "registers"),
        ("prbs", {"registers": 4.0}, "registers"),
        ("prbs", {"registers": True}, "registers"),
        ("prbs", {"registers": 4, "divider": 0}, "divider"),
        ("prbs", {"registers": 4, "amplitude": -1.0}, "amplitude"),
        ("prbs", {"registers": 4, "amplitude": float("nan")}, "amplitude"),
        ("prbs", {"registers": 4, "offset": float("inf")}, "offset"),
        ("prbs", {"registers": 4, "state": [0, 0, 0, 0]}, "state"),
        ("prbs", {"registers": 4, "state": [1, 0, 1]}, "state"),
        ("prbs", {"registers": 4, "state": 0}, "state"),
        ("prbs", {"registers": 4, "state": 16}, "state"),
        ("prbs", {"registers": 4, "state": "1111"}, "state"),
        ("prbs", {"registers": 4, "enabled": "yes"}, "enabled"),
        ("multisine", {"period": 2}, "period"),
        ("multisine", {"period": 64, "harmonics": "even"}, "harmonics"),
        ("multisine", {"period": 64, "harmonics": [0, 3]}, "harmonics"),
        ("multisine", {"period": 64, "harmonics": [32]}, "harmonics"),
        ("multisine", {"period": 64, "harmonics": [3, 3]}, "harmonics"),
        ("multisine", {"period": 64, "harmonics": []}, "harmonics"),
        ("multisine", {"period": 64, "harmonics": [1.5]}, "harmonics"),
        ("multisine", {"period": 64, "harmonics": "odd", "k_max": 32}, "k_max"),
        ("multisine", {"period": 64, "harmonics": [1, 3], "k_max": 9}, "k_max"),
    ],
)
def test_bad_settings_raise_parameter_error(kind: str, settings: dict, match: str) -> None:
    with pytest.raises(ParameterError, match=match):
        make_excitation(kind, **settings)


def test_bad_runtime_arguments() -> None:
    sig = Prbs(registers=4)
    with pytest.raises(ParameterError, match="n_samples"):
        sig.generate(-1)
    with pytest.raises(ParameterError, match="k must be"):
        sig.seek(-3)
    with pytest.raises(ParameterError, match="k must be"):
        sig.value_at(2.0)  # type: ignore[arg-type]
    assert sig.generate(0).shape == (0,)
    assert sig.sample_index == 0


def test_core_excitation_does_not_import_rclpy() -> None:
    code = "import sys, clid_ros.core.excitation; assert 'rclpy' not in sys.modules"
    subprocess.run([sys.executable, "-c", code], check=True)
