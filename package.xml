<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>lsn_ros</name>
  <version>0.1.0</version>
  <description>
    Event-driven tactile perception with location spiking neurons (Kang et al.):
    Hybrid_LIF_GNN and Hybrid_SRM_FC for object recognition and slip detection,
    live ROS 2 nodes, rosbag2 training and evaluation.
  </description>
  <maintainer email="lsn-ros@example.com">lsn_ros maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <!-- PyTorch and rosbags have no rosdep key that installs the pinned versions we test
       (torch==2.13.0, rosbags==0.11.9): they are pip dependencies, see requirements.txt. -->

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-hypothesis</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
