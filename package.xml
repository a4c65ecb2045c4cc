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

  <!-- Every third-party import of lsn_ros/ and msg_adapters/ is a dependency here
       (test/test_packaging_manifest.py checks it with an import scan). -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <!-- launch/lsn_ros.launch.py -->
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-sklearn</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <!-- rosdep keys, as found in ros/rosdistro rosdep/python.yaml (checked Dec 2026):
       - torch: the only key is python3-pytorch-pip (pip: torch), and it is an alias of
         migrate_eol_2025_04_30_python3_pytorch_pip, i.e. scheduled for removal; there is
         no python3-torch key. It is declared so that rosdep installs a torch at all; it
         installs an unpinned one, while we test torch==2.13.0 (requirements.txt).
       - rosbags: no key (neither python3-rosbags nor python3-rosbags-pip): a pip
         dependency, rosbags==0.11.9 in requirements.txt.
       - threadpoolctl (imported beside scikit-learn): no key; python3-sklearn pulls it in
         (Debian python3-sklearn depends on python3-threadpoolctl), pip: requirements.txt. -->
  <exec_depend>python3-pytorch-pip</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-hypothesis</test_depend>
  <test_depend>python3-flake8</test_depend>
  <test_depend>python3-pydocstyle</test_depend>
  <!-- test only, no rosdep key: torch-geometric (reference TAGConv), colcon (layout test);
       both pinned in requirements-test.txt -->

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
