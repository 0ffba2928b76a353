<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>nv_bringup</name>
  <version>0.1.0</version>
  <description>
    What starts the NV thermometry suite: the suite's description (nv_bringup.suite), its
    launch file, every parameter file, the pip-only supervisor nv-suite that starts the same
    nodes as processes, and the closed-loop demo nv-demo with its status line. The only package
    that depends on all node packages (it starts them; it imports none of them).
  </description>
  <maintainer email="maintainers@nv-suite.invalid">NV thermometry suite maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>nv_bridge</exec_depend>
  <exec_depend>nv_core</exec_depend>
  <exec_depend>nv_msgs_py</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <!-- The nodes that launch/nv_suite.launch.py, nv-suite and nv-demo start as processes (never
       imported), and the launch packages (the launch file only; not on the pip-only set-up). -->
  <exec_depend>nv_sequencer</exec_depend>
  <exec_depend>nv_sim_backend</exec_depend>
  <exec_depend>nv_estimator</exec_depend>
  <exec_depend>nv_recording</exec_depend>
  <exec_depend>nv_pulse_streamer</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>

  <test_depend>ament_copyright</test_depend>
  <test_depend>nv_copyright</test_depend>
  <test_depend>ament_flake8</test_depend>
  <test_depend>ament_pep257</test_depend>
  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
