"""vibrometer_driver: the laser vibrometer's car speed -> SpeedBlock.

A managed (lifecycle) node over one source (by default a LabJack analog input reading the
vibrometer controller's velocity voltage, ``v = U * k``). ``sign`` (+1/-1) makes the car's
forward speed positive (the beam's direction). Publishes ``rig/vibrometer/speed`` (relative).

    ros2 run vbi_ros vibrometer_driver --ros-args --params-file config/drivers.yaml
"""
from __future__ import annotations

import array
import sys
from typing import List, Optional

import numpy as np

from vbi_ros.nodes.driver_base import AssembledBlock, make_driver_class, run_driver
from vbi_ros.nodes.source_factory import DriverConfig

NODE_NAME = "vibrometer_driver"


def fill_speed(msg, cfg: DriverConfig, block: AssembledBlock) -> None:
    speed = cfg.sign * block.values[:, 0].astype(float)
    msg.n_samples = int(speed.shape[0])
    msg.speed = array.array("d", np.ascontiguousarray(speed).tobytes())
    msg.status = array.array("B", block.status[:, 0].astype("u1").tobytes())


_cls = None


def driver_class():
    global _cls
    if _cls is None:
        from vbi_msgs.msg import SpeedBlock
        _cls = make_driver_class("vibrometer", SpeedBlock, fill_speed, NODE_NAME)
    return _cls


def main(args: Optional[List[str]] = None) -> int:
    return run_driver(lambda: driver_class()(), args)


if __name__ == "__main__":
    sys.exit(main())
