"""The package builds with colcon (ament_python) and its installed executables run the suite."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from clid_ros.cli import build_parser
from clid_ros.launcher import make_plan
from clid_ros.nodes import common as c

from .rosutil import isolate_ros
from .test_nodes import run_until_results

REPO = Path(__file__).resolve().parent.parent
NODES = ("plant", "controller", "loop", "excitation", "estimator", "designer")
EXAMPLES = ("example_joints", "example_pid", "example_base")
IGNORE = shutil.ignore_patterns(
    ".venv",
    ".git",
    "build",
    "install",
    "log",
    "__pycache__",
    "*.egg-info",
    ".pytest_cache",
    ".mypy_cache",
    ".ruff_cache",
)


@pytest.fixture(scope="module")
def colcon_install(tmp_path_factory: pytest.TempPathFactory) -> Path:
    ws = tmp_path_factory.mktemp("ws")
    shutil.copytree(REPO, ws / "src" / "clid_ros", ignore=IGNORE)
    env = dict(os.environ)
    env["PATH"] = f"{Path(sys.executable).parent}:{env.get('PATH', '')}"
    proc = subprocess.run(
        [sys.executable, "-m", "colcon", "build", "--base-paths", "src"],
        cwd=ws,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return ws / "install" / "clid_ros"


def test_install_tree_layout(colcon_install: Path) -> None:
    lib = colcon_install / "lib" / "clid_ros"
    for exe in (*NODES, *EXAMPLES, "clid"):
        assert (lib / exe).is_file() and os.access(lib / exe, os.X_OK), exe
    marker = colcon_install / "share" / "ament_index" / "resource_index" / "packages" / "clid_ros"
    assert marker.is_file()
    assert (colcon_install / "share" / "clid_ros" / "package.xml").is_file()
    for name in ("simubf", "fopdt_mpc", "itcli5", "integrator"):
        assert (colcon_install / "share" / "clid_ros" / "config" / f"{name}.yaml").is_file()
    for name in ("joint_loop", "base_loop"):
        assert (colcon_install / "share" / "clid_ros" / "examples" / f"{name}.yaml").is_file()


def test_installed_nodes_run_the_suite(colcon_install: Path, tmp_path: Path) -> None:
    """What `ros2 run clid_ros <node>` starts: install/clid_ros/lib/clid_ros/<node>."""
    isolate_ros()
    site = next((colcon_install / "lib").glob("python3*/site-packages"))
    os.environ["PYTHONPATH"] = f"{site}:{os.environ.get('PYTHONPATH', '')}"
    try:
        where = subprocess.run(
            [sys.executable, "-c", "import clid_ros; print(clid_ros.__file__)"],
            capture_output=True,
            text=True,
            cwd=tmp_path,
            check=True,
        )
        assert where.stdout.strip().startswith(str(site)), where.stdout
        parser, _ = build_parser()
        args = parser.parse_args(
            [
                "launch",
                "--scenario",
                "simubf",
                "--samples",
                "200",
                "--params-file",
                str(colcon_install / "share/clid_ros/config/simubf.yaml"),
            ]
        )
        plan = make_plan(args)
        plan.executable_prefix = colcon_install / "lib" / "clid_ros"
        results, _ = run_until_results(plan, [c.TOPIC_RESULT], tmp_path)
        assert results[c.TOPIC_RESULT]["samples"] == 200
    finally:
        os.environ["PYTHONPATH"] = os.environ["PYTHONPATH"].split(":", 1)[1]
