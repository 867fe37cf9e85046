<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>compliance_planner</name>
  <version>0.1.0</version>
  <description>
    Plans the fingertip springs and joint gains with which a multi-fingered hand makes a grasped
    object behave like a chosen 6x6 operational stiffness about a chosen compliance centre, and
    explains which stiffness elements a grasp cannot realize.
  </description>
  <maintainer email="maintainers@users.noreply.complianceplanner.example">compliance_planner maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>pinocchio</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <!-- the report's PNG metadata -->
  <exec_depend>python3-pil</exec_depend>
  <!-- No rosdep keys (neither in rosdep's base.yaml / python.yaml nor a package of Jazzy's
       distribution.yaml), so not listed here: one unknown key makes `rosdep install` resolve
       nothing. They come from PyPI, pinned in requirements.txt (`pip install -r
       requirements.txt -c constraints.txt`): mcap and mcap-ros2-support (bags) with the lz4 and
       zstandard that mcap pulls in (chunk compressions), example-robot-data (the Allegro URDF of
       config/allegro_right.yaml), daqp (optional solver) and, for the tests, rosbags (an
       independent bag reader). test/test_colcon.py lists the keys that were checked. -->

  <test_depend>ament_flake8</test_depend>
  <test_depend>ament_pep257</test_depend>
  <test_depend>ament_xmllint</test_depend>
  <!-- test_xmllint runs the xmllint binary -->
  <test_depend>libxml2-utils</test_depend>
  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-hypothesis</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
