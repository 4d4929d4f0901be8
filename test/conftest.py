"""Fixtures shared by every test directory that starts DDS participants.

``ros_test_env``: the run's isolated ROS graph (one per test session): a ROS_DOMAIN_ID in
1..101 locked for this run, localhost-only discovery, ROS_LOG_DIR in a temp dir,
``fastdds shm clean`` before and after (vbi_ros/testing/ros_env.py). Directories add their own
contexts, probes and child-process fixtures on top of it.
"""
from __future__ import annotations

import pytest

from vbi_ros.testing import ros_env


@pytest.fixture(scope="session")
def ros_test_env():
    """The run's isolated graph, applied to os.environ of this process for the session."""
    ros_env.require_ros()
    env = ros_env.RosTestEnv()
    ros_env.fastdds_shm_clean()
    env.apply()
    try:
        yield env
    finally:
        env.close()
        ros_env.fastdds_shm_clean()


@pytest.fixture
def ros_context(ros_test_env):
    """An initialised rclpy Context of its own for one test."""
    with ros_env.rclpy_context(ros_test_env.domain_id) as context:
        yield context


@pytest.fixture
def ros_executor(ros_context):
    from rclpy.executors import SingleThreadedExecutor

    executor = SingleThreadedExecutor(context=ros_context)
    try:
        yield executor
    finally:
        executor.shutdown(timeout_sec=1.0)
