"""Launch the rtds node graph on a real ROS 2 Jazzy install (ros2 launch rtds_bringup rtds.launch.py).

Arguments: preset (paper_section5 | paper_experiment | a YAML path), mode (stepped | realtime),
duration_s, beam_model (single_mode | fe), autostart (true: each node configures, activates, runs once and
exits; false: managed lifecycle nodes, driven with `ros2 lifecycle set /beam_node configure` ... activate,
downstream first: beam, transfer, msd). The nodes, their parameters and environment are
rtds_bringup.graph.describe_graph's, the description rtds_experiment starts as processes: each node gets the
preset as its parameter file and the same `-p` overrides, exactly as `ros2 run <pkg> <exe> --ros-args
--params-file <preset> -p ...` would on separate hosts, and the rtds Fast DDS profile
(config/fastdds_profile.xml) unless FASTRTPS_DEFAULT_PROFILES_FILE is set already. No recorder observes this
graph (no ``observers`` overrides). (Not exercised by the tests here: the launch package is not on PyPI; the
tests check describe_graph.)
"""

from pathlib import Path

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from rtds_bringup.graph import describe_graph, fastdds_profile, resolve_preset


def _nodes(context):
    share = Path(get_package_share_directory("rtds_bringup"))
    graph = describe_graph(
        resolve_preset(share, LaunchConfiguration("preset").perform(context)),
        LaunchConfiguration("mode").perform(context),
        float(LaunchConfiguration("duration_s").perform(context)),
        LaunchConfiguration("beam_model").perform(context),
        managed=LaunchConfiguration("autostart").perform(context).lower() != "true",
        recorded=False, profile=fastdds_profile(share))
    return [Node(package=node.package, executable=node.executable, parameters=[str(node.parameter_file)],
                 ros_arguments=list(node.overrides), additional_env=dict(node.environment), output="screen")
            for node in graph]


def generate_launch_description():
    return LaunchDescription([
        DeclareLaunchArgument("preset", default_value="paper_experiment"),
        DeclareLaunchArgument("mode", default_value="realtime"),
        DeclareLaunchArgument("duration_s", default_value="60.0"),
        DeclareLaunchArgument("beam_model", default_value="single_mode"),
        DeclareLaunchArgument("autostart", default_value="true"),
        OpaqueFunction(function=_nodes),
    ])
