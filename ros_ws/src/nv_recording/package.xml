<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>nv_recording</name>
  <version>0.1.0</version>
  <description>
    Recording and replay of the NV thermometry suite: the recorder node (every topic of a sensor
    namespace to an MCAP bag in the rosbag2 layout), the bag helpers, play (a recording back on
    its topics), nv-replay (ROS-free re-analysis: info, estimate, export, report, repair),
    the Foxglove layout and the live view (nv-live: the topics over the Foxglove WebSocket
    protocol, with the pip package foxglove-sdk).
  </description>
  <maintainer email="maintainers@nv-suite.invalid">NV thermometry suite maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>nv_bridge</exec_depend>
  <exec_depend>nv_core</exec_depend>
  <exec_depend>nv_msgs_py</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>

  <test_depend>ament_copyright</test_depend>
  <test_depend>nv_copyright</test_depend>
  <test_depend>ament_flake8</test_depend>
  <test_depend>ament_pep257</test_depend>
  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
