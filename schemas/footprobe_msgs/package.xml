<?xml version="1.0"?>
<package format="3">
  <name>footprobe_msgs</name>
  <version>1.0.0</version>
  <description>footprobe's probe, session and exploration messages, from its .proto schemas</description>
  <maintainer email="footprobe@example.org">footprobe</maintainer>
  <license>BSD-3-Clause</license>
  <buildtool_depend>ament_cmake</buildtool_depend>
  <buildtool_depend>rosidl_default_generators</buildtool_depend>
  <depend>std_msgs</depend>
  <exec_depend>rosidl_default_runtime</exec_depend>
  <member_of_group>rosidl_interface_packages</member_of_group>
  <export><build_type>ament_cmake</build_type></export>
</package>
