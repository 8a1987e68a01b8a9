<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>rtds_bringup</name>
  <version>0.1.0</version>
  <description>Parameter presets (config/*.yaml) for rtds experiments.</description>
  <maintainer email="rtds@example.org">rtds developers</maintainer>
  <license>Apache-2.0</license>
  <exec_depend>rtds_core</exec_depend>
  <exec_depend>rtds_analysis</exec_depend>
  <exec_depend>rtds_common</exec_depend>
  <exec_depend>rtds_msd_model</exec_depend>
  <exec_depend>rtds_transfer</exec_depend>
  <exec_depend>rtds_beam_emulator</exec_depend>
  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
