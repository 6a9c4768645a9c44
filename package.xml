<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>rrrp_dynamics</name>
  <version>0.1.0</version>
  <description>Online inverse-dynamics feedforward (Newton–Euler + GMRES) for a 6-RR-RP-RR parallel manipulator with offset universal joints.</description>
  <maintainer email="maintainers@rrrp-dynamics.invalid">rrrp_dynamics maintainers</maintainer>
  <license>Apache-2.0</license>

  <!-- Every dependency by its rosdep key: rosdep installs them (see doc/ros.md). -->
  <depend>rclpy</depend>
  <depend>builtin_interfaces</depend>
  <depend>rcl_interfaces</depend>
  <depend>std_msgs</depend>
  <depend>geometry_msgs</depend>
  <depend>sensor_msgs</depend>
  <depend>diagnostic_msgs</depend>
  <depend>trajectory_msgs</depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-numba</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <!-- The twin over ROS (hexapod_sim_node) and display.launch.py: the sim time, the
       robot description drawn from joint_states, RViz with share/rrrp_dynamics/rviz. -->
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>robot_state_publisher</exec_depend>
  <exec_depend>rviz2</exec_depend>
  <!-- The twin (plant, simulate, hexapod_sim_node): MuJoCo has no rosdep key: pip install
       mujoco (the package's sim extra); its tests skip without it, saying so. -->
  <!-- rrrp-dynamics plot and demo. -->
  <exec_depend>python3-matplotlib</exec_depend>
  <!-- The bag tools (make-bag, replay, compare, demo) also need rosbags, which has no rosdep
       key: pip install 'rosbags>=0.11,<0.12' (their tests skip without it, saying so). -->

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-hypothesis</test_depend>
  <test_depend>ament_index_python</test_depend>
  <test_depend>ament_flake8</test_depend>
  <test_depend>ament_pep257</test_depend>
  <!-- test_ros_tools.py: the ros2 CLI and launch. -->
  <test_depend>ros2run</test_depend>
  <test_depend>ros2launch</test_depend>
  <test_depend>ros2param</test_depend>
  <test_depend>ros2topic</test_depend>
  <test_depend>ros2pkg</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
