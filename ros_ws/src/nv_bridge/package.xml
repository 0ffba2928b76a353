<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>nv_bridge</name>
  <version>0.1.0</version>
  <description>
    The ROS side shared by every node of the NV thermometry suite: conversions between nv_core
    values, plain dicts and the nv_msgs_py messages (message to dict duck-typed and ROS-free,
    for MCAP replay), and the node runtime (parameters, --help, health, main loop).
  </description>
  <maintainer email="maintainers@nv-suite.invalid">NV thermometry suite maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>lifecycle_msgs</exec_depend>
  <exec_depend>nv_core</exec_depend>
  <exec_depend>nv_msgs_py</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>rclpy</exec_depend>

  <test_depend>ament_copyright</test_depend>
  <test_depend>nv_copyright</test_depend>
  <test_depend>ament_flake8</test_depend>
  <test_depend>ament_pep257</test_depend>
  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
