"""
The closed loop over ROS: the MuJoCo twin, the feedforward node, a controller, a player.

    ros2 launch rrrp_dynamics sim.launch.py
    ros2 launch rrrp_dynamics sim.launch.py mode:=real_time speed:=4
    ros2 launch rrrp_dynamics sim.launch.py controller:=pd model_file:=/path/to/model.yaml

Starts, in ``namespace``, all with use_sim_time (the sim publishes /clock):

- ``hexapod_sim_node``: the twin, assembled at the trajectory's first pose and twist;
  lock_step (one period per command, the load of each period waited for) or real_time;
- ``inverse_dynamics_node``: sync_policy exact, publish_joint_states false (joint_states is
  the sim's), no joint wrenches;
- ``hexapod_sim_controller``: leg PD + the node's actuator_efforts as feedforward
  (``controller``: pd+ff, pd or ff), publishing ``commands``;
- ``setpoint_player``: the trajectory (``trajectory``, ``condition``, ``speed``, ``rate``,
  ``duration``) into the node's inputs, one setpoint a tick of the sim's clock.

The nodes' parameters are those ``make sim`` gives them (``rrrp_dynamics.sim_run
.loop_parameters``).  Beside it, ``display.launch.py``'s robot_state_publisher and rviz2
draw the twin from its joint_states (doc/twin.md).
"""
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

ARGUMENTS = {
    'namespace': ('', 'Namespace of the four nodes and their topics.'),
    'mode': ('lock_step', "The sim's mode: lock_step or real_time."),
    'controller': ('pd+ff', 'pd+ff (leg PD + feedforward), pd or ff.'),
    'trajectory': ('paper', "'paper' or a setpoint CSV (solve's input columns)."),
    'condition': ('3', "The paper's condition (1, 2, 3)."),
    'speed': ('1.0', 'S times as fast as the paper.'),
    'rate': ('1000.0', 'Control rate (Hz).'),
    'duration': ('0.0', 'Only the first this many seconds (0: all).'),
    'model_file': ('', "Model YAML file ('' = the paper model)."),
    'bandwidth': ('20.0', 'Bandwidth of the leg PD (Hz).'),
}


def _nodes(context):
    """Make the four nodes with the parameters of sim_run.loop_parameters."""
    from rrrp_dynamics import simulate
    from rrrp_dynamics.model import default_model, load_model
    from rrrp_dynamics.sim_run import LOOP_NODES, loop_parameters

    value = {name: LaunchConfiguration(name).perform(context) for name in ARGUMENTS}
    model = load_model(value['model_file']) if value['model_file'] else default_model()
    options = {'mode': value['mode'], 'rate': float(value['rate']),
               'trajectory': value['trajectory'], 'condition': int(value['condition']),
               'speed': float(value['speed']), 'duration': float(value['duration']),
               'model_file': value['model_file'] or None,
               'bandwidth': float(value['bandwidth'])}
    setpoints = simulate.trajectory_setpoints(model, options['trajectory'],
                                              options['condition'], options['rate'],
                                              options['speed'], options['duration'])
    parameters = loop_parameters(setpoints, value['controller'], **options)
    return [Node(package='rrrp_dynamics', executable=LOOP_NODES[name][1], name=name,
                 namespace=value['namespace'],
                 parameters=[{**params, 'use_sim_time': True}],
                 output='screen', emulate_tty=True)
            for name, params in parameters.items()]


def generate_launch_description():
    arguments = [DeclareLaunchArgument(name, default_value=default, description=text)
                 for name, (default, text) in ARGUMENTS.items()]
    return LaunchDescription(arguments + [OpaqueFunction(function=_nodes)])
