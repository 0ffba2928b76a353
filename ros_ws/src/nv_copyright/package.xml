<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>nv_copyright</name>
  <version>0.1.0</version>
  <description>
    The project's copyright-header check (ament_copyright is not on PyPI): one implementation
    that every package's test/test_copyright.py calls. A test dependency only.
  </description>
  <maintainer email="maintainers@nv-suite.invalid">NV thermometry suite maintainers</maintainer>
  <license>Apache-2.0</license>

  <test_depend>ament_copyright</test_depend>
  <test_depend>ament_flake8</test_depend>
  <test_depend>ament_pep257</test_depend>
  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
