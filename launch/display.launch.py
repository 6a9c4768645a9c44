"""
Show the machine: robot_state_publisher with the paper model's URDF beside the node.

    ros2 launch rrrp_dynamics display.launch.py
    ros2 launch rrrp_dynamics display.launch.py rviz:=true
    ros2 launch rrrp_dynamics display.launch.py rviz:=true with_node:=false  # by sim.launch
    ros2 launch rrrp_dynamics display.launch.py urdf_file:=/path/to/machine.urdf \
        model_file:=/path/to/model.yaml

The node publishes all 36 joints of the legs on ``joint_states`` (``leg<j>_joint<i>``, the
URDF's joint names); robot_state_publisher turns them into the TF tree of the open tree,
where each leg's tip lands on the platform's P_j.  The URDF is the one the package installs
(``rrrp-dynamics describe --format urdf`` of the paper model); for another model file, write
its URDF with ``describe --model`` and pass both.  Needs the ROS packages
robot_state_publisher (and rviz2 for ``rviz:=true``, with the installed
``share/rrrp_dynamics/rviz/hexapod.rviz``: the robot model, and the twin's platform_pose when
sim.launch.py runs beside).
"""
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, IncludeLaunchDescription, OpaqueFunction
from launch.conditions import IfCondition
from launch.launch_description_sources import PythonLaunchDescriptionSource
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue
from launch_ros.substitutions import FindPackageShare


def _state_publisher(context):
    """Make robot_state_publisher with the URDF file's text as its robot_description."""
    path = LaunchConfiguration('urdf_file').perform(context)
    with open(path, encoding='utf-8') as stream:
        description = stream.read()
    return [Node(
        package='robot_state_publisher',
        executable='robot_state_publisher',
        namespace=LaunchConfiguration('namespace'),
        parameters=[{'robot_description': ParameterValue(description, value_type=str)}],
        output='screen',
    )]


def generate_launch_description():
    share = FindPackageShare('rrrp_dynamics')
    arguments = [
        DeclareLaunchArgument('namespace', default_value='',
                              description='Namespace of the nodes and their topics.'),
        DeclareLaunchArgument('urdf_file',
                              default_value=PathJoinSubstitution([share, 'urdf',
                                                                  'rrrp_hexapod.urdf']),
                              description='The URDF (rrrp-dynamics describe --format urdf).'),
        DeclareLaunchArgument('model_file', default_value='',
                              description="The node's model YAML file (default: its params "
                                          "file's, else the paper model)."),
        DeclareLaunchArgument('rviz', default_value='false', description='Also start rviz2.'),
        DeclareLaunchArgument('with_node', default_value='true',
                              description='Start inverse_dynamics_node too (false beside '
                                          'sim.launch.py, whose twin publishes joint_states).'),
        DeclareLaunchArgument('rviz_config',
                              default_value=PathJoinSubstitution([share, 'rviz',
                                                                  'hexapod.rviz']),
                              description="rviz2's configuration (the robot model, the "
                                          "twin's platform_pose)."),
    ]
    node = IncludeLaunchDescription(
        PythonLaunchDescriptionSource(PathJoinSubstitution(
            [share, 'launch', 'inverse_dynamics.launch.py'])),
        launch_arguments={'namespace': LaunchConfiguration('namespace'),
                          'model_file': LaunchConfiguration('model_file')}.items(),
        condition=IfCondition(LaunchConfiguration('with_node')))
    rviz = Node(package='rviz2', executable='rviz2', output='screen',
                arguments=['-d', LaunchConfiguration('rviz_config')],
                namespace=LaunchConfiguration('namespace'),
                condition=IfCondition(LaunchConfiguration('rviz')))
    return LaunchDescription([*arguments, node, OpaqueFunction(function=_state_publisher),
                              rviz])
