<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>terra_ros</name>
  <version>0.1.0</version>
  <description>Dynamic terramechanics (Irani 2011) for ROS 2: virtual single-wheel testbed,
    online UKF estimation of soil and oscillation parameters, MCAP bag tools and
    model-vs-data residual analysis; several wheels by namespace, YAML launch files.</description>
  <maintainer email="terra-ros@example.com">terra_ros developers</maintainer>
  <license>Apache-2.0</license>

  <!-- ROS packages the nodes import (terra_ros/nodes/*.py) -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>rmw_fastrtps_cpp</exec_depend>

  <!-- Python dependencies (setup.py install_requires), by rosdep key.  From ros/rosdistro's
       rosdep/python.yaml: numpy, scipy, yaml, matplotlib, filterpy-pip.  Not defined there
       (or not for Ubuntu noble): the four keys after them, defined in rosdep/terra_ros.yaml
       (README "ROS 2 workspace" says how to add it to rosdep's sources). -->
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-filterpy-pip</exec_depend>
  <exec_depend>python3-rosbags-pip</exec_depend>
  <exec_depend>python3-mcap-pip</exec_depend>
  <exec_depend>python3-mcap-ros2-support-pip</exec_depend>
  <exec_depend>python3-numba-pip</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
