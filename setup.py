"""ament_python package vbi_ros.

On the rig PC (ROS 2 Jazzy installed) ``colcon build`` uses this file and rclpy comes
from the system. Standalone (CI, laptops) ``pip install -e .[ros,dev]`` takes rclpy and
the message packages from the ``ros-jazzy-*`` wheels (the ``ros`` extra).
"""
import glob
import os

from setuptools import find_packages, setup

package_name = "vbi_ros"

ROS_WHEELS = [
    "ros-jazzy-rclpy==7.1.6",
    "ros-jazzy-rmw-fastrtps-cpp==8.4.3",
    "ros-jazzy-std-msgs==5.3.6",
    "ros-jazzy-sensor-msgs==5.3.6",
    "ros-jazzy-geometry-msgs==5.3.6",
    "ros-jazzy-diagnostic-msgs==5.3.6",
    "ros-jazzy-lifecycle-msgs==2.0.3",
    "ros-jazzy-rosgraph-msgs==2.0.3",
    "ros-jazzy-std-srvs==5.3.6",
]


def tree(directory):
    """data_files entries that install ``directory`` under share/vbi_ros, keeping its layout."""
    entries = {}
    for path in glob.glob(os.path.join(directory, "**", "*"), recursive=True):
        if os.path.isfile(path):
            dest = os.path.join("share", package_name, os.path.dirname(path))
            entries.setdefault(dest, []).append(path)
    return sorted(entries.items())


setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test", "test.*", "bench"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        *tree("config"),
        *tree("launch"),
    ],
    python_requires=">=3.10",
    install_requires=["numpy>=1.24", "scipy>=1.10", "PyYAML>=6.0", "matplotlib>=3.6"],
    extras_require={
        "ros": ROS_WHEELS,
        # the compiled stepping kernel (vbi_ros/model/kernel.py); without it the same code
        # runs uncompiled, correct but ~100x slower
        "fast": ["numba>=0.60"],
        "dask": ["dask[distributed]"],
        "devices": ["pyserial>=3.5", "pymodbus>=3.6"],
        "bags": ["rosbags>=0.10", "mcap>=1.1", "mcap-ros2-support>=0.5", "asammdf>=7"],
        "dev": ["pytest>=7", "hypothesis>=6"],
    },
    zip_safe=True,
    maintainer="vbi_ros developers",
    maintainer_email="vbi-ros@example.org",
    description="Acquisition and live modal prediction for a vehicle-bridge-interaction rig",
    license="Apache-2.0",
    tests_require=["pytest"],
    entry_points={
        "console_scripts": [
            "vbi = vbi_ros.cli:main",
            "displacement_driver = vbi_ros.nodes.displacement_driver:main",
            "vibrometer_driver = vbi_ros.nodes.vibrometer_driver:main",
            "recorder = vbi_ros.nodes.recorder:main",
            "replay = vbi_ros.nodes.replay:main",
            "predictor = vbi_ros.nodes.predictor:main",
        ],
    },
)
