"""Where the package's configuration lives, in a source checkout, a pip install or a colcon
install (share/vbi_ros/config)."""
from __future__ import annotations

import os
import sys


def config_dir() -> str:
    env = os.environ.get("VBI_ROS_CONFIG")
    if env:
        return env
    here = os.path.dirname(os.path.abspath(__file__))
    candidates = [os.path.join(os.path.dirname(here), "config"),
                  os.path.join(sys.prefix, "share", "vbi_ros", "config")]
    try:  # a colcon / ROS install
        from ament_index_python.packages import get_package_share_directory
        candidates.append(os.path.join(get_package_share_directory("vbi_ros"), "config"))
    except Exception:  # noqa: BLE001 - ament_index absent or package not indexed
        pass
    for c in candidates:
        if os.path.isdir(c):
            return c
    raise FileNotFoundError("vbi_ros config directory not found; set VBI_ROS_CONFIG")


def scenario_path(name_or_path: str) -> str:
    """A scenario given by path, or by name in config/scenarios/."""
    if os.path.exists(name_or_path):
        return name_or_path
    name = name_or_path if name_or_path.endswith(".yaml") else name_or_path + ".yaml"
    path = os.path.join(config_dir(), "scenarios", name)
    if not os.path.exists(path):
        avail = sorted(f[:-5] for f in os.listdir(os.path.join(config_dir(), "scenarios")) if f.endswith(".yaml"))
        raise FileNotFoundError(f"scenario '{name_or_path}' not found (available: {', '.join(avail)})")
    return path
