<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>nv_core</name>
  <version>0.1.0</version>
  <description>
    ROS-free physics and mathematics library of the NV thermometry suite: hydrogel
    transduction, exact Lindblad dynamics of a single NV centre, pulse programs
    (Ramsey, QSP-inspired Euler sequences, spin echo, CPMG), Fisher information and
    duty-cycle figures of merit, optimal control and the reproduction of the paper.
  </description>
  <maintainer email="maintainers@nv-suite.invalid">NV thermometry suite maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-threadpoolctl</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>

  <test_depend>ament_copyright</test_depend>
  <test_depend>nv_copyright</test_depend>
  <test_depend>ament_flake8</test_depend>
  <test_depend>ament_pep257</test_depend>
  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
