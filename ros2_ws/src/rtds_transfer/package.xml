<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>rtds_transfer</name>
  <version>0.1.0</version>
  <description>The transfer system: delays the interface command (delay line of rtds_core).</description>
  <maintainer email="rtds@example.org">rtds developers</maintainer>
  <license>Apache-2.0</license>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>trajectory_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>rtds_common</exec_depend>
  <exec_depend>rtds_core</exec_depend>
  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
