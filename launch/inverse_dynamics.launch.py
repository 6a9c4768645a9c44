"""Launch rrrp_dynamics' inverse_dynamics_node with its parameter file.

    ros2 launch rrrp_dynamics inverse_dynamics.launch.py
    ros2 launch rrrp_dynamics inverse_dynamics.launch.py namespace:=robot1 \
        model_file:=/path/to/model.yaml params_file:=/path/to/params.yaml

Topics are relative, so ``namespace`` moves all of them (but /diagnostics) under it.  Remap
the setpoint inputs to a controller's topics by adding ``remappings`` below, e.g.
``('pose_setpoint', '/controller/pose_reference')``.
"""
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue
from launch_ros.substitutions import FindPackageShare


def generate_launch_description():
    default_params = PathJoinSubstitution(
        [FindPackageShare('rrrp_dynamics'), 'config', 'inverse_dynamics_node.yaml'])
    arguments = [
        DeclareLaunchArgument('namespace', default_value='',
                              description='Namespace of the node and its topics.'),
        DeclareLaunchArgument('params_file', default_value=default_params,
                              description='Node parameter file.'),
        DeclareLaunchArgument('model_file', default_value='',
                              description="Model YAML file ('' = the embedded paper model, "
                                          'same as share/rrrp_dynamics/config/'
                                          'paper_6rrrprr.yaml).'),
        DeclareLaunchArgument('log_level', default_value='info',
                              description='Logging level of the node.'),
    ]
    node = Node(
        package='rrrp_dynamics',
        executable='inverse_dynamics_node',
        name='inverse_dynamics_node',
        namespace=LaunchConfiguration('namespace'),
        parameters=[LaunchConfiguration('params_file'),
                    {'model_file': ParameterValue(LaunchConfiguration('model_file'),
                                                  value_type=str)}],
        ros_arguments=['--log-level', LaunchConfiguration('log_level')],
        output='screen',
        emulate_tty=True,
    )
    return LaunchDescription(arguments + [node])
