"""Node settings declared once (clid_ros/settings.py): the parameter files, the CLI flags and
the estimator configuration all come from the settings classes (no ROS graph here; the
declared parameters and the params-file start are tested in test_nodes.py)."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from clid_ros import settings as st
from clid_ros.bag.writer import DEFAULT_FLUSH_PERIOD
from clid_ros.cli import build_parser, estimator_config
from clid_ros.core.estimators import EstimatorConfig, GainSchedule
from clid_ros.core.scenarios import SCENARIOS, build
from clid_ros.runtime import sched

REPO = Path(__file__).resolve().parent.parent


@pytest.mark.parametrize("name", list(SCENARIOS))
def test_committed_config_is_what_the_generator_writes(name: str) -> None:
    """CI catches a config/*.yaml that drifted from SCENARIOS or the settings."""
    path = REPO / "config" / f"{name}.yaml"
    fix = "python -m clid_ros.settings --write-config config/"
    assert path.read_text() == st.render_yaml(name), f"{path} is out of date: run {fix}"


def test_check_config_command(tmp_path: Path) -> None:
    cmd = [sys.executable, "-m", "clid_ros.settings"]
    assert subprocess.run([*cmd, "--check-config", str(REPO / "config")]).returncode == 0
    subprocess.run([*cmd, "--write-config", str(tmp_path)], check=True, capture_output=True)
    (tmp_path / "itcli5.yaml").write_text("plant: {}\n")
    bad = subprocess.run([*cmd, "--check-config", str(tmp_path)], capture_output=True, text=True)
    assert bad.returncode == 1 and "itcli5" in bad.stderr


@pytest.mark.parametrize("name", list(SCENARIOS))
def test_config_files_hold_the_scenario(name: str) -> None:
    """Read back as ROS would (YAML), the files give every node the scenario's own values,
    each of its parameter's type, and wait counts that match who subscribes."""
    doc = yaml.safe_load((REPO / "config" / f"{name}.yaml").read_text())
    setup = build(name)
    params = {node: doc[node]["ros__parameters"] for node in st.CONFIG_NODES}
    for node, p in params.items():
        obj = st.from_params(st.NODE_SETTINGS[node], p)  # types, ranges, choices
        assert p["samples"] == setup.samples and p["scenario"] == name, node
        assert st.values(obj).items() >= p.items()
    assert params["excitation"]["amplitude"] == setup.excitation.amplitude
    assert params["estimator"]["na"] == setup.model["na"]
    # y: the controller and the estimator (y_source plant); u: plant and estimator; x: controller
    assert [params[n]["wait_for_subscribers"] for n in ("plant", "controller", "excitation")] == [
        2, 2, 1]  # fmt: skip


def test_wait_counts_follow_the_subscriptions() -> None:
    nodes = st.scenario_settings("simubf")
    nodes["estimator"] = st.EstimatorSettings(y_source="controller")
    nodes["recorder"] = st.RecorderSettings(path="x.mcap")
    got = st.with_wait_counts(nodes)
    assert [got[n].wait_for_subscribers for n in ("plant", "controller", "excitation")] == [  # type: ignore[attr-defined]
        2, 3, 2]  # fmt: skip
    # the estimator waits for the recorder on its outputs (none without a recorder)
    assert got["estimator"].wait_for_subscribers == 1  # type: ignore[attr-defined]
    del nodes["recorder"]
    assert st.with_wait_counts(nodes)["estimator"].wait_for_subscribers == 0  # type: ignore[attr-defined]


def test_a_recording_launch_matches_both_ends_of_the_estimator_outputs() -> None:
    """``clid launch --record``: the estimator waits for the recorder's subscriptions, the
    recorder for the estimator's publishers, before either lets the loop start (a recorder
    matched after the loop's 0.3 s had recorded no estimate in 2 of 10 runs)."""
    from clid_ros.cli import build_parser
    from clid_ros.launcher import make_plan

    args = build_parser()[0].parse_args(["launch", "--scenario", "simubf", "--record", "x.mcap"])
    plan = make_plan(args, recorder=True)
    assert plan.nodes["estimator"]["wait_for_subscribers"] == 1
    assert set(plan.nodes["recorder"]["wait_for_publishers"]) == {
        "/" + t.lstrip("/") for t in st.ESTIMATOR_OUTPUTS}  # fmt: skip
    cmd = plan.command("recorder")
    assert any(a.startswith("wait_for_publishers:=['/clid/estimator/model',") for a in cmd)


def test_settings_defaults_are_valid_and_agree_with_the_code() -> None:
    for cls in st.NODE_SETTINGS.values():
        st.validate(cls())
        names = [s.name for _, s in st.specs(cls)]
        assert len(names) == len(set(names)), cls
    assert st.REALTIME_PRIORITY.range == (0, sched.MAX_PRIORITY)
    assert st.RecorderSettings().flush_period == DEFAULT_FLUSH_PERIOD
    bad = {"seed": -1, "mode": "fast", "lam1": 2.0, "fin": float("nan"), "injection": "x"}
    for name, value in bad.items():
        cls = st.EstimatorSettings if name in ("lam1", "fin") else st.PlantSettings
        with pytest.raises(st.ParameterError, match=name):
            st.from_params(cls, {name: value})


def parse(*argv: str):  # type: ignore[no-untyped-def]
    return build_parser()[0].parse_args(list(argv))


def test_estimator_flags_keep_their_names_and_defaults() -> None:
    documented = {"algorithm": "afcloe", "na": None, "nb": None, "d": None, "nc": None,
                  "fin": 1000.0, "lam1": None, "lam0": None, "trace": None, "trace_max": None,
                  "filter_after": None, "two_pass": False}  # fmt: skip
    for argv in (["identify", "f.csv"], ["launch"]):
        args = vars(parse(*argv))
        assert {k: args[k] for k in documented} == documented, argv
    launch = vars(parse("launch"))
    assert (launch["validate_every"], launch["publish_every"]) == (500, 1)
    report = vars(parse("report", "f.csv", "--out", "x"))
    assert report["algorithm"] == "afcloe" and "validate_every" not in report
    args = parse("identify", "f.csv", "--na", "3", "--trace", "50", "--filter-after", "7",
                 "--lam1", "0.99", "--algorithm", "fcloe")  # fmt: skip
    assert (args.na, args.trace, args.filter_after, args.lam1) == (3, 50.0, 7, 0.99)
    with pytest.raises(SystemExit):
        parse("identify", "f.csv", "--algorithm", "nope")


def test_flags_give_the_estimator_configuration() -> None:
    """CLI → settings → EstimatorConfig equals the configuration written out directly."""
    args = parse("identify", "f.csv", "--nb", "3", "--lam1", "0.98", "--lam0", "0.99",
                 "--trace", "20", "--trace-max", "100", "--filter-after", "9")  # fmt: skip
    ref = EstimatorConfig("afcloe", 2, 3, 1, nc=2, fin=1000.0, filter_after=9,
                          schedule=GainSchedule(lam1=0.98, lam0=0.99, trace_target=20.0,
                                                trace_max=100.0))  # fmt: skip
    assert estimator_config(args, {"na": 2, "nb": 2, "d": 1, "nc": 2}) == ref
    plain = estimator_config(parse("identify", "f.csv", "--algorithm", "rls"),
                             {"na": 1, "nb": 1, "d": 0})  # fmt: skip
    assert plain == EstimatorConfig("rls", 1, 1, 0)
    from clid_ros.cli import CliError

    with pytest.raises(CliError, match=r"^--na is required"):
        estimator_config(parse("identify", "f.csv"), None)
    with pytest.raises(CliError, match=r"^--lam1: lam1 must be in"):
        estimator_config(parse("identify", "f.csv", "--lam1", "1.5"), {"na": 1, "nb": 1, "d": 0})
    with pytest.raises(CliError, match=r"^--fin: fin must be in \[1e-09, "):
        estimator_config(parse("identify", "f.csv", "--fin", "-1"), {"na": 1, "nb": 1, "d": 0})


def test_default_gain_schedule_depends_on_the_algorithm() -> None:
    """lam1/lam0 not given (flag absent, parameter at 0): the algorithm's default schedule, the
    same for clid (flags), the estimator node (parameters) and the core (no schedule given);
    a given lam1 or lam0 wins, the other one stays the algorithm's."""
    from clid_ros.core.estimators import DEFAULT_SCHEDULES

    orders = {"na": 2, "nb": 2, "d": 0}
    for alg, (lam1, lam0) in DEFAULT_SCHEDULES.items():
        expected = GainSchedule(lam1=lam1, lam0=lam0)
        cli = estimator_config(parse("identify", "f.csv", "--algorithm", alg), orders).schedule
        node = st.estimator_config(st.from_params(st.EstimatorSettings, {"algorithm": alg}),
                                   orders).schedule  # fmt: skip
        core = EstimatorConfig(alg, 2, 2, 0).schedule
        assert cli == node == core == expected == st.EstimatorSettings(algorithm=alg).schedule()
    assert DEFAULT_SCHEDULES["xcloe"] == (0.99, 0.999)
    forgetting = {a: v for a, v in DEFAULT_SCHEDULES.items() if v != (1.0, 1.0)}
    assert forgetting == {"xcloe": (0.99, 0.999), "rels": (0.99, 0.999), "rml": (0.98, 0.995)}
    x = ("identify", "f.csv", "--algorithm", "xcloe")
    assert estimator_config(parse(*x, "--lam1", "0.95"), orders).schedule == GainSchedule(
        lam1=0.95, lam0=0.999
    )
    assert estimator_config(parse(*x, "--lam1", "1", "--lam0", "1"), orders).schedule == (
        GainSchedule()
    )
    given = st.from_params(st.EstimatorSettings, {"algorithm": "xcloe", "lam0": 1.0})
    assert st.estimator_config(given, orders).schedule == GainSchedule(lam1=0.99, lam0=1.0)
    assert EstimatorConfig("xcloe", 2, 2, 0, schedule=GainSchedule()).schedule.kind == (
        "decreasing gain"
    )
    assert EstimatorConfig("xcloe", 2, 2, 0).schedule.kind == "variable forgetting"


def test_launch_passes_the_given_schedule_or_the_unset_value() -> None:
    """``clid launch`` hands the estimator node ``lam1``/``lam0`` = 0 when not given (the node
    resolves the algorithm's default like ``clid identify``), the flag's value when given."""
    from clid_ros.launcher import make_plan

    plan = make_plan(parse("launch", "--scenario", "simubf", "--algorithm", "xcloe"))
    est = plan.nodes["estimator"]
    assert (est["lam1"], est["lam0"]) == (0.0, 0.0)
    node = st.estimator_config(st.from_params(st.EstimatorSettings, est), None)
    assert node.schedule == GainSchedule(lam1=0.99, lam0=0.999)
    plan = make_plan(parse("launch", "--scenario", "simubf", "--algorithm", "xcloe",
                           "--lam1", "0.97", "--lam0", "1"))  # fmt: skip
    est = plan.nodes["estimator"]
    assert (est["lam1"], est["lam0"]) == (0.97, 1.0)


def test_readme_lists_every_node_parameter() -> None:
    text = (REPO / "README.md").read_text()
    section = text[text.index("### Node parameters") :]
    section = section[: section.index("\n### ", 5)]
    listed = set(re.findall(r"`([a-z_0-9]+(?:\.[A-Za-z_]+)?)`", section))
    # the dotted families are written once: `pid.kp/ki/…`, `rst.R/S/T`
    listed |= {f"{g}.{k}" for g, ks in re.findall(r"`(pid|dmc|rst)\.([A-Za-z_/]+)`", section)
               for k in ks.split("/")}  # fmt: skip
    for node, cls in st.NODE_SETTINGS.items():
        missing = {s.name for _, s in st.specs(cls)} - listed
        assert not missing, f"README 'Node parameters' does not list {node}: {sorted(missing)}"
    assert st.REALTIME_PRIORITY.name in listed
