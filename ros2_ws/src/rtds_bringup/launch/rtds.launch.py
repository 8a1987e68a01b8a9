"""Launch the rtds node graph on a real ROS 2 Jazzy install (ros2 launch rtds_bringup rtds.launch.py).

Arguments: preset (paper_section5 | paper_experiment | a YAML path), mode (stepped | realtime),
duration_s, beam_model (single_mode | fe), autostart (true: each node configures, activates, runs once and
exits; false: managed lifecycle nodes, driven with `ros2 lifecycle set /beam_node configure` ... activate,
downstream first: beam, transfer, msd). Each node gets the preset as its parameter file, exactly
as `ros2 run <pkg> <exe> --ros-args --params-file <preset>` would on separate hosts, and the rtds Fast DDS
profile (config/fastdds_profile.xml) unless FASTRTPS_DEFAULT_PROFILES_FILE is set already.
(Not exercised by the tests here: the launch package is not on PyPI; rtds_experiment starts the same
executables as processes.)
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction, SetEnvironmentVariable
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node


def _nodes(context):
    preset = LaunchConfiguration("preset").perform(context)
    if not preset.endswith(".yaml"):
        preset = os.path.join(get_package_share_directory("rtds_bringup"), "config", preset + ".yaml")
    overrides = {
        "mode": LaunchConfiguration("mode").perform(context),
        "duration_s": float(LaunchConfiguration("duration_s").perform(context)),
        "beam_model": LaunchConfiguration("beam_model").perform(context),
        "autostart": LaunchConfiguration("autostart").perform(context).lower() == "true",
    }
    share = get_package_share_directory("rtds_bringup")
    profile = os.environ.get("FASTRTPS_DEFAULT_PROFILES_FILE") or os.path.join(share, "config", "fastdds_profile.xml")
    return [
        SetEnvironmentVariable("FASTRTPS_DEFAULT_PROFILES_FILE", profile),
        Node(package="rtds_msd_model", executable="msd_node", parameters=[preset, overrides], output="screen"),
        Node(package="rtds_transfer", executable="transfer_node", parameters=[preset, overrides], output="screen"),
        Node(package="rtds_beam_emulator", executable="beam_node", parameters=[preset, overrides], output="screen"),
    ]


def generate_launch_description():
    return LaunchDescription([
        DeclareLaunchArgument("preset", default_value="paper_experiment"),
        DeclareLaunchArgument("mode", default_value="realtime"),
        DeclareLaunchArgument("duration_s", default_value="60.0"),
        DeclareLaunchArgument("beam_model", default_value="single_mode"),
        DeclareLaunchArgument("autostart", default_value="true"),
        OpaqueFunction(function=_nodes),
    ])
