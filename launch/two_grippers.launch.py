r"""Two grippers, each with its own tactile driver: lsn_ros.launch.py twice, in the
namespaces ``left_gripper`` and ``right_gripper``.

    ros2 launch lsn_ros two_grippers.launch.py
    ros2 launch lsn_ros two_grippers.launch.py mode:=perception \
        left_global_frames:=left_tactile_link right_global_frames:=right_tactile_link \
        left_classifier_params:=/robot/config/left_classifier.yaml

Each gripper's nodes read ``<namespace>/tactile/events`` (its driver's topic, remap with
``<side>_events_topic:=``), take the frame ids of its own driver (``<side>_finger_frames``,
``<side>_global_frames``, comma-separated; empty = the params file's) and have their own
params files (``<side>_classifier_params``, ``<side>_slip_detector_params``, default the
shipped ``config/<node>.yaml``). ``mode`` (separate | perception | managed),
``autostart``, ``log_level`` and ``use_sim_time`` apply to both.
"""
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, GroupAction, IncludeLaunchDescription
from launch.launch_description_sources import PythonLaunchDescriptionSource
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution
from launch_ros.substitutions import FindPackageShare

#: namespace of each gripper
SIDES = {'left': 'left_gripper', 'right': 'right_gripper'}
#: lsn_ros.launch.py arguments both grippers share
SHARED = ('mode', 'autostart', 'log_level', 'use_sim_time')
#: lsn_ros.launch.py arguments each gripper sets for itself (<side>_<name>)
PER_SIDE = ('events_topic', 'finger_frames', 'global_frames', 'classifier_params',
            'slip_detector_params')


def _gripper(side: str, namespace: str) -> GroupAction:
    args = {'namespace': namespace,
            **{name: LaunchConfiguration(name) for name in SHARED},
            **{name: LaunchConfiguration(f'{side}_{name}') for name in PER_SIDE}}
    launch_file = PathJoinSubstitution([FindPackageShare('lsn_ros'), 'launch',
                                        'lsn_ros.launch.py'])
    return GroupAction([IncludeLaunchDescription(
        PythonLaunchDescriptionSource(launch_file), launch_arguments=args.items())],
        scoped=True)


def generate_launch_description() -> LaunchDescription:
    config = PathJoinSubstitution([FindPackageShare('lsn_ros'), 'config'])
    declared = [
        DeclareLaunchArgument('mode', default_value='separate',
                              description='separate | perception | managed'),
        DeclareLaunchArgument('autostart', default_value='false',
                              description='mode:=managed: configure and activate at launch'),
        DeclareLaunchArgument('log_level', default_value='info',
                              description='log level of every node'),
        DeclareLaunchArgument('use_sim_time', default_value='false',
                              description='follow /clock'),
    ]
    for side in SIDES:
        declared += [
            DeclareLaunchArgument(f'{side}_events_topic', default_value='tactile/events',
                                  description=f'{side} gripper: PointCloud2 event topic '
                                  '(relative: in its namespace)'),
            DeclareLaunchArgument(f'{side}_finger_frames', default_value='',
                                  description=f'{side} gripper: comma-separated frame id '
                                  'of each finger\'s packets'),
            DeclareLaunchArgument(f'{side}_global_frames', default_value='',
                                  description=f'{side} gripper: comma-separated frame id(s) '
                                  'of packets with global taxel indices'),
            DeclareLaunchArgument(
                f'{side}_classifier_params',
                default_value=PathJoinSubstitution([config, 'classifier.yaml']),
                description=f'{side} gripper: params file of the classifier'),
            DeclareLaunchArgument(
                f'{side}_slip_detector_params',
                default_value=PathJoinSubstitution([config, 'slip_detector.yaml']),
                description=f'{side} gripper: params file of the slip detector'),
        ]
    return LaunchDescription([*declared, *[_gripper(s, ns) for s, ns in SIDES.items()]])
