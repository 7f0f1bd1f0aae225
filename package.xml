<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>gear_rig_sim</name>
  <version>0.1.0</version>
  <description>
    A virtual spur-gear test rig: a gear pair with optional one-way clutches at the
    driver and/or the load under periodic excitation, exposed as ROS 2 nodes that
    publish DTE, ODTE, gear displacements and clutch states.
  </description>
  <maintainer email="maintainers@gear-rig-sim.invalid">gear_rig_sim maintainers</maintainer>
  <license>Apache-2.0</license>

  <!-- ROS 2 packages (in this repo's venv they come from the ros-jazzy-* wheels). -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <!-- launch/rig_sweep.launch.py (on a real ROS install; the demo does without) -->
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>

  <!-- Python libraries with Debian/rosdep keys. -->
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-numba</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>

  <!-- pip keys: these are rosdep keys resolved with pip (the "*-pip" convention of
       rosdistro's python.yaml), because mcap, mcap-ros2-support, rosbags and rerun-sdk have
       no Debian package. rosbags' typestore gives the recorder its message definitions. -->
  <exec_depend>python3-mcap-pip</exec_depend>
  <exec_depend>python3-mcap-ros2-support-pip</exec_depend>
  <exec_depend>python3-rosbags-pip</exec_depend>
  <exec_depend>python3-rerun-sdk-pip</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
