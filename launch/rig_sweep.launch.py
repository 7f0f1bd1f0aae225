"""
The demo's three processes as a ROS 2 launch file, for a machine with a real Jazzy install.

    ros2 launch gear_rig_sim rig_sweep.launch.py
    ros2 launch gear_rig_sim rig_sweep.launch.py preset:=sweep_cb_driver.yaml bag:=/tmp/cb_bag

sim_node runs as fast as it can (the sweep steps it), recorder_node writes the bag, and
sweep_node runs the preset from config/ and exits; the launch then shuts the rest down. This is
what ``make demo`` (``gear_rig_sim.cli.demo``) does without ros2 launch, which is not installable
from PyPI; the demo additionally waits for the recorder before starting the sweep.
"""
import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, EmitEvent, RegisterEventHandler
from launch.event_handlers import OnProcessExit
from launch.events import Shutdown
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution
from launch_ros.actions import Node


def generate_launch_description():
    config = os.path.join(get_package_share_directory('gear_rig_sim'), 'config')
    preset = LaunchConfiguration('preset')
    sweep = Node(package='gear_rig_sim', executable='sweep_node', name='sweep_node',
                 output='screen',
                 parameters=[PathJoinSubstitution([config, preset]),
                             {'output_dir': LaunchConfiguration('output_dir')}])
    return LaunchDescription([
        DeclareLaunchArgument('preset', default_value='sweep_quick.yaml',
                              description='sweep preset file in share/gear_rig_sim/config'),
        DeclareLaunchArgument('bag', default_value='rig_sweep_bag',
                              description='bag directory the recorder creates'),
        DeclareLaunchArgument('output_dir', default_value='.',
                              description='where the sweep writes its CSV and JSON'),
        Node(package='gear_rig_sim', executable='sim_node', name='sim_node', output='screen',
             parameters=[os.path.join(config, 'sim_node.yaml'),
                         {'real_time_factor': 0.0, 'paused': True}]),
        Node(package='gear_rig_sim', executable='recorder_node', name='recorder_node',
             output='screen', parameters=[{'output': LaunchConfiguration('bag')}]),
        sweep,
        RegisterEventHandler(OnProcessExit(
            target_action=sweep, on_exit=[EmitEvent(event=Shutdown(reason='sweep done'))])),
    ])
