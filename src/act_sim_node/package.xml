<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>act_sim_node</name>
  <version>0.1.0</version>
  <description>MuJoCo simulation of the ALOHA Transfer Cube and Bimanual Insertion tasks as a lockstep ROS 2 node, plus the scripted demonstration generator.</description>
  <maintainer email="harness@example.com">ACT evaluation harness team</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
