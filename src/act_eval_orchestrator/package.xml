<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>act_eval_orchestrator</name>
  <version>0.1.0</version>
  <description>Replays shared pose suites across ACT policy variants and seeds, records MCAP episodes, scores and compares them.</description>
  <maintainer email="harness@example.com">ACT evaluation harness team</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>act_sim_node</exec_depend>
  <exec_depend>act_policy_node</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
