"""Launch the lsn_ros perception nodes with their params files.

    ros2 launch lsn_ros lsn_ros.launch.py
    ros2 launch lsn_ros lsn_ros.launch.py namespace:=left_hand use_sim_time:=true \\
        events_topic:=/left_hand/tactile/events

Starts ``classifier`` and ``slip_detector`` (``lib/lsn_ros/<executable>``) with
``share/lsn_ros/config/<node>.yaml`` (every parameter with its default; copy it and pass
your own with ``classifier_params:=`` / ``slip_detector_params:=``). ``use_sim_time:=true``
follows ``/clock``, e.g. from ``replay`` with ``publish_clock:=true``.
"""
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution
from launch_ros.actions import Node
from launch_ros.substitutions import FindPackageShare


def generate_launch_description() -> LaunchDescription:
    config = PathJoinSubstitution([FindPackageShare('lsn_ros'), 'config'])
    namespace = LaunchConfiguration('namespace')
    use_sim_time = LaunchConfiguration('use_sim_time')
    events = LaunchConfiguration('events_topic')
    return LaunchDescription([
        DeclareLaunchArgument('namespace', default_value='',
                              description='namespace of both nodes (e.g. left_hand)'),
        DeclareLaunchArgument('use_sim_time', default_value='false',
                              description='follow /clock (replay publish_clock:=true)'),
        DeclareLaunchArgument('events_topic', default_value='tactile/events',
                              description='the tactile driver\'s PointCloud2 event topic'),
        DeclareLaunchArgument(
            'classifier_params',
            default_value=PathJoinSubstitution([config, 'classifier.yaml']),
            description='params file of the classifier'),
        DeclareLaunchArgument(
            'slip_detector_params',
            default_value=PathJoinSubstitution([config, 'slip_detector.yaml']),
            description='params file of the slip detector'),
        Node(package='lsn_ros', executable='classifier', name='classifier',
             namespace=namespace, output='screen',
             parameters=[LaunchConfiguration('classifier_params'),
                         {'use_sim_time': use_sim_time}],
             remappings=[('tactile/events', events)]),
        Node(package='lsn_ros', executable='slip_detector', name='slip_detector',
             namespace=namespace, output='screen',
             parameters=[LaunchConfiguration('slip_detector_params'),
                         {'use_sim_time': use_sim_time}],
             remappings=[('tactile/events', events)]),
    ])
