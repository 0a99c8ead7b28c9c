"""setuptools build for the assembler_ros ament_python package."""

import os
from glob import glob

from setuptools import find_packages, setup

PACKAGE = "assembler_ros"


def files_in(folder):
    # Regular files only; glob of a missing folder is [] so optional
    # folders (launch/, msg_docs/) don't break the build.
    return [p for p in sorted(glob(os.path.join(folder, "*"))) if os.path.isfile(p)]


data_files = [
    ("share/ament_index/resource_index/packages", ["resource/" + PACKAGE]),
    ("share/" + PACKAGE, ["package.xml"]),
]
for folder in ("config", "launch", "msg_docs"):
    found = files_in(folder)
    if found:
        data_files.append((os.path.join("share", PACKAGE, folder), found))

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test", "test.*"]),
    data_files=data_files,
    # ROS wheels (rclpy, *_msgs) are deliberately absent: on a ROS machine
    # they come from apt, here from requirements.txt via scripts/env.sh.
    install_requires=[
        "numpy",
        "scipy",
        "PyYAML",
        "python-can",
        "cantools",
        "casadi",
        "coal",
        "tqdm",
        "matplotlib",
        "dask",
        "distributed",
    ],
    zip_safe=True,
    maintainer="assembler_ros maintainers",
    maintainer_email="assembler-ros@example.org",
    description="Planner and driver for a robot of 4 chained Stewart platforms",
    license="Apache-2.0",
    # Not `tests_require`: setuptools >= 72 rejects it with a warning on
    # every build ("Unknown distribution option"); this is what
    # `ros2 pkg create` emits on Jazzy.
    extras_require={"test": ["pytest"]},
    entry_points={
        "console_scripts": [
            "assembler = assembler_ros.cli:main",
            "leg_driver = assembler_ros.nodes.leg_driver:main",
            "planner = assembler_ros.nodes.planner:main",
            "state = assembler_ros.nodes.state:main",
            "assembler_sim = assembler_ros.nodes.sim:main",
            "assembler_client = assembler_ros.client:main",
        ],
        # can.Bus(interface='ipc', channel=...): the simulator's bus between processes
        "can.interface": ["ipc = assembler_ros.sim.ipc_bus:IpcBus"],
    },
)
