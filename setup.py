"""ament_python package definition for clid_ros (see package.xml)."""

from glob import glob

from setuptools import find_packages, setup

PACKAGE = "clid_ros"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test", "test.*", "benchmarks"]),
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/config", glob("config/*.yaml")),
        (f"share/{PACKAGE}/examples", glob("examples/*.yaml")),
        (f"share/{PACKAGE}/bags", glob("bags/*")),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="clid_ros developers",
    maintainer_email="clid_ros@example.com",
    description="Online closed-loop system identification (CLOE family) as a ROS 2 node suite",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "clid = clid_ros.cli:main",
            "plant = clid_ros.nodes.run:plant",
            "controller = clid_ros.nodes.run:controller",
            "loop = clid_ros.nodes.run:loop",
            "excitation = clid_ros.nodes.run:excitation",
            "estimator = clid_ros.nodes.run:estimator",
            "recorder = clid_ros.nodes.run:recorder",
            "player = clid_ros.nodes.run:player",
            "designer = clid_ros.nodes.run:designer",
            "example_joints = clid_ros.nodes.run:example_joints",
            "example_pid = clid_ros.nodes.run:example_pid",
            "example_base = clid_ros.nodes.run:example_base",
        ],
    },
)
