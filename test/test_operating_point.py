"""Identification on deviations from the operating point (clid_ros/core/online.py OperatingPoint).

The loop is the example joint of the README (clid_ros/examples): ``v(k+1) = a v(k) + b0 u(k)``
under control_toolbox's PI, at rest at 0.5 rad/s before the identification starts, then a
±0.2 PRBS-like reference around it. The truth is the joint's exact discretisation.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from clid_ros.core.errors import ParameterError
from clid_ros.core.estimators import EstimatorConfig
from clid_ros.core.online import Events, OnlineIdentifier, OnlineSettings
from clid_ros.core.pidforms import pid_rst

A_TRUE, B0_TRUE = 0.9753099120283326, 0.04938017594333477  # the elbow at 100 Hz
T = 0.01
KP, KI = 2.0, 5.0
RST_PI = pid_rst("control_toolbox", kp=KP, ki=KI, kd=0.0, sample_time=T)


def joint_loop(n: int = 1500, pre: int = 500, setpoint: float = 0.5, noise: float = 0.0,
               seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:  # fmt: skip
    """``pre`` samples at rest at ``setpoint``, then ``n`` samples with the excitation; the last
    ``n`` are returned (y, u, r): the identification starts on a loop at its operating point."""
    rng = np.random.default_rng(seed)
    x = np.repeat(rng.choice([-0.2, 0.2], size=n // 2 + 1), 2)[:n]
    r = setpoint + np.r_[np.zeros(pre), x]
    v = integral = 0.0
    y = np.zeros(n + pre)
    u = np.zeros(n + pre)
    for k in range(n + pre):
        y[k] = v + noise * rng.standard_normal()
        e = r[k] - y[k]
        u[k] = KP * e + integral  # control_toolbox: the integral after the command
        integral += KI * T * e
        v = A_TRUE * v + B0_TRUE * u[k]
    return y[pre:], u[pre:], r[pre:]


def identifier(op: str, injection: str = "setpoint") -> OnlineIdentifier:
    controller = RST_PI.for_injection(injection)
    settings = OnlineSettings(config=EstimatorConfig("cloe", 1, 1, 0), controller=controller,
                              injection=injection, sample_time=T, operating_point=op)  # fmt: skip
    return OnlineIdentifier(settings, Events())


def block_theta(op: str, y: np.ndarray, u: np.ndarray, r: np.ndarray) -> np.ndarray:
    ident = identifier(op)
    stamps = np.arange(y.size, dtype=np.int64) * round(T * 1e9)
    ident.add_samples(stamps, y, u, r)
    return ident.estimator.theta


def sample_theta(op: str, y: np.ndarray, u: np.ndarray, r: np.ndarray) -> OnlineIdentifier:
    ident = identifier(op)
    for k in range(y.size):
        stamp = k * round(T * 1e9)
        ident.add("y", stamp, {"y": float(y[k])})
        ident.add("u", stamp, {"u": float(u[k]), "r": float(r[k])})
    return ident


def test_deviations_identify_a_loop_at_its_operating_point() -> None:
    """Noise-free: from deviations the estimate is the one of the same loop started from rest
    at 0 (the loop is linear: to 1e-9), which is the joint's model to 1e-4 after 1500 samples;
    from the absolute values the predictor's start from 0 is taken for dynamics (bias above
    1e-2)."""
    y, u, r = joint_loop()
    truth = [-A_TRUE, B0_TRUE]
    dev = block_theta("first", y, u, r)
    assert_allclose(dev, block_theta("none", *joint_loop(setpoint=0.0)), rtol=0, atol=1e-9)
    assert_allclose(dev, truth, rtol=0, atol=1e-4)
    biased = block_theta("none", y, u, r)
    assert np.max(np.abs(biased - truth)) > 1e-2


def test_noisy_deviations_are_unbiased() -> None:
    """With noise σ = 0.01 (the example joint's): 10 runs from the operating point are within
    3e-3 of the truth (over 20 seeds the deviations give the mean [−0.9754, 0.0494], spread
    σ = [1.3e-3, 5e-4]; the absolute values [−0.9874, 0.0551]: a bias of 8 σ on a, 12 σ on b0)."""
    for seed in range(10):
        y, u, r = joint_loop(noise=0.01, seed=seed)
        th = block_theta("first", y, u, r)
        assert abs(th[0] + A_TRUE) < 3e-3 and abs(th[1] - B0_TRUE) < 3e-3, (seed, th)


def test_sample_by_sample_equals_block_with_nan_first_samples() -> None:
    """The live path (add, sample by sample) and the block path (add_samples) subtract the same
    operating point from the same samples: the first with a finite y (here the third)."""
    y, u, r = joint_loop(n=400, noise=0.01, seed=3)
    y[:2] = math.nan
    live = sample_theta("first", y, u, r)
    assert_allclose(live.estimator.theta, block_theta("first", y, u, r), rtol=0, atol=1e-12)
    assert live.operating_point is not None
    assert live.operating_point.as_dict() == {"y": y[2], "u": u[2], "r": y[2]}


def test_operating_point_is_forgotten_on_reset() -> None:
    y, u, r = joint_loop(n=50)
    ident = sample_theta("first", y, u, r)
    assert ident.operating_point is not None and ident.operating_point.values is not None
    ident.reset()
    assert ident.operating_point.values is None


def test_actuator_injection_leaves_the_excitation_as_it_is() -> None:
    ident = identifier("first", "actuator")
    assert ident.operating_point is not None
    ident.operating_point.take(0.5, 1.2)
    assert ident.operating_point.as_dict() == {"y": 0.5, "u": 1.2, "r": 0.0}


def test_bad_operating_point_refused() -> None:
    with pytest.raises(ParameterError, match="operating_point must be one of none, first"):
        identifier("mean")
