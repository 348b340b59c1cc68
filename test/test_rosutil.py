"""test/rosutil.py's isolation keeps the caller's ROS_DOMAIN_ID and gives the environment back."""

from __future__ import annotations

import os

import pytest

from .rosutil import ISOLATION_KEYS, isolate_ros, isolated_ros


def test_isolate_keeps_a_given_domain_and_picks_one_otherwise() -> None:
    env = {"ROS_DOMAIN_ID": "42", "ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET"}
    got = isolate_ros(env)
    assert env["ROS_DOMAIN_ID"] == "42" and env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
    assert got == env and got is not env
    for unset in ({}, {"ROS_DOMAIN_ID": ""}):
        env = dict(unset)
        isolate_ros(env)
        assert 1 <= int(env["ROS_DOMAIN_ID"]) <= 200  # Fast DDS accepts 0..232


@pytest.mark.parametrize("domain", ["17", None])
def test_isolated_ros_restores_the_callers_environment(
    monkeypatch: pytest.MonkeyPatch, domain: str | None
) -> None:
    for k in ISOLATION_KEYS:
        monkeypatch.delenv(k, raising=False)
    if domain is not None:
        monkeypatch.setenv("ROS_DOMAIN_ID", domain)
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "SUBNET")
    before = {k: os.environ.get(k) for k in ISOLATION_KEYS}
    with isolated_ros() as env:
        assert os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
        assert env["ROS_DOMAIN_ID"] == os.environ["ROS_DOMAIN_ID"]
        if domain is not None:
            assert os.environ["ROS_DOMAIN_ID"] == domain
    assert {k: os.environ.get(k) for k in ISOLATION_KEYS} == before
