"""The simulated rig instead of devices: `vbi sim-rig` runs the emulated sensors and
vibrometer (real device protocols on a pty and Modbus TCP) fed by the rig model, the drivers
read them exactly as on the rig, and the predictor and recorder run as on the rig.

    ros2 launch vbi_ros sim.launch.py [scenario:=one_car_low_speed]

`vbi sim-rig --params-out FILE` writes the drivers' parameters wired to its emulators; this
launch file asks it for them at a fixed path before it starts the drivers.
"""
import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, ExecuteProcess, IncludeLaunchDescription, TimerAction
from launch.launch_description_sources import PythonLaunchDescriptionSource
from launch.substitutions import LaunchConfiguration

SHARE = get_package_share_directory("vbi_ros")
SIM_PARAMS = "/tmp/vbi_sim_rig_drivers.yaml"


def generate_launch_description():
    return LaunchDescription([
        DeclareLaunchArgument("scenario", default_value="one_car_low_speed"),
        DeclareLaunchArgument("namespace", default_value=""),
        ExecuteProcess(cmd=["vbi", "sim-rig", "--scenario", LaunchConfiguration("scenario"),
                            "--params-out", SIM_PARAMS, "--loop"], output="screen"),
        # the emulators are up within a second; the drivers retry configure with backoff anyway
        TimerAction(period=2.0, actions=[IncludeLaunchDescription(
            PythonLaunchDescriptionSource(os.path.join(SHARE, "launch", "rig.launch.py")),
            launch_arguments={"drivers_params": SIM_PARAMS,
                              "namespace": LaunchConfiguration("namespace")}.items())]),
    ])
