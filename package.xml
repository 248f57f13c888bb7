<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>ballscrew_thermal</name>
  <version>0.1.0</version>
  <description>
    Live thermal twin of a machine-tool ball-screw axis: finite difference model of the
    screw with the nut as a moving heat source (Li et al.), thermal growth and positioning
    offset, calibration against measured data, ROS 2 nodes and rosbag tools.
  </description>
  <maintainer email="maintainers@ballscrew-thermal.invalid">ballscrew_thermal maintainers</maintainer>
  <license>Apache-2.0</license>

  <!-- ROS packages the nodes import -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <!-- Python packages (install_requires of setup.py) -->
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <exec_depend>python3-rosbags-pip</exec_depend>
  <!-- mcap: no rosdep key installs it alone; mcap-ros2-support (pip) requires it -->
  <exec_depend>mcap-ros2-support</exec_depend>

  <!-- the [test] extra of setup.py -->
  <test_depend>ament_flake8</test_depend>
  <test_depend>ament_pep257</test_depend>
  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-pytest-xdist</test_depend>
  <test_depend>python3-hypothesis</test_depend>
  <test_depend>python3-mypy</test_depend>
  <test_depend>python3-types-pyyaml</test_depend>
  <test_depend>python3-catkin-pkg</test_depend>
  <!-- grimp (test_layers.py): no rosdep key; pip install grimp, or the [test] extra -->

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
