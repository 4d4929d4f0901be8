"""displacement_driver: the laser displacement sensors under the plate -> DisplacementBlock.

A managed (lifecycle) node; everything but the message layout lives in ``driver_base``
(lifecycle, merge, stamps, reconnects, diagnostics) and ``source_factory`` (parameters ->
sources). Publishes ``rig/displacement`` (relative: ``/rig/displacement`` in the root
namespace, ``/<ns>/rig/displacement`` under ``-r __ns:=/<ns>``).

    ros2 run vbi_ros displacement_driver --ros-args --params-file config/drivers.yaml
    .venv/bin/displacement_driver --ros-args --params-file config/drivers.yaml
    python -m vbi_ros.nodes.displacement_driver --ros-args -p autostart:=true ...

Parameters: see ``config/drivers.yaml`` and ``source_factory.parameter_specs``.
"""
from __future__ import annotations

import array
import sys
from typing import List, Optional

from vbi_ros.nodes.driver_base import AssembledBlock, make_driver_class, run_driver
from vbi_ros.nodes.source_factory import DriverConfig

NODE_NAME = "displacement_driver"


def fill_displacement(msg, cfg: DriverConfig, block: AssembledBlock) -> None:
    msg.channel_names = list(cfg.channels)
    msg.positions = array.array("d", cfg.positions)
    msg.n_samples = int(block.values.shape[0])
    msg.displacement = array.array("d", block.values.astype(float).ravel().tobytes())
    msg.status = array.array("B", block.status.astype("u1").ravel().tobytes())


_cls = None


def driver_class():
    """The node class (built on first use: importing this module does not import rclpy)."""
    global _cls
    if _cls is None:
        from vbi_msgs.msg import DisplacementBlock
        _cls = make_driver_class("displacement", DisplacementBlock, fill_displacement, NODE_NAME)
    return _cls


def main(args: Optional[List[str]] = None) -> int:
    return run_driver(lambda: driver_class()(), args)


if __name__ == "__main__":
    sys.exit(main())
