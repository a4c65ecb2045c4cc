r"""Launch the lsn_ros perception nodes with their params files.

    ros2 launch lsn_ros lsn_ros.launch.py
    ros2 launch lsn_ros lsn_ros.launch.py namespace:=left_hand use_sim_time:=true \
        events_topic:=/left_hand/tactile/events
    ros2 launch lsn_ros lsn_ros.launch.py mode:=perception \
        classifier_checkpoint:=/models/my_objects.pt global_frames:=tactile_sensor_link
    ros2 launch lsn_ros lsn_ros.launch.py mode:=managed autostart:=true log_level:=debug
    ros2 launch lsn_ros lsn_ros.launch.py enable_classifier:=false input_type:=frames \
        frames_topic:=/driver/taxels

``mode`` picks the executables (``lib/lsn_ros/<executable>``):

* ``separate`` (default): ``classifier`` and ``slip_detector``, one process each;
* ``perception``: both nodes in ONE process (torch loaded once); with only one node
  enabled, that node's own executable runs instead;
* ``managed``: ``managed_classifier`` and ``managed_slip_detector`` (lifecycle nodes,
  started unconfigured; ``autostart:=true`` configures and activates them).

The nodes keep their names (``classifier``, ``slip_detector``) in every mode, so the params
files ``share/lsn_ros/config/<node>.yaml`` (every parameter with its default; copy one and
pass it with ``classifier_params:=`` / ``slip_detector_params:=``) apply unchanged. The
other arguments, left empty, leave the params file's value; set, they override it.
``use_sim_time:=true`` follows ``/clock``, e.g. from ``replay`` with ``publish_clock:=true``.
"""
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, EmitEvent, LogInfo, OpaqueFunction, \
    RegisterEventHandler
from launch.events import matches_action
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution
from launch_ros.actions import LifecycleNode, Node
from launch_ros.event_handlers import OnStateTransition
from launch_ros.events.lifecycle import ChangeState
from launch_ros.substitutions import FindPackageShare

#: lifecycle_msgs/msg/Transition ids (configure, activate)
TRANSITION_CONFIGURE, TRANSITION_ACTIVATE = 1, 3

#: node name -> (plain executable, managed executable, params file in config/)
NODES = {
    'classifier': ('classifier', 'managed_classifier', 'classifier.yaml'),
    'slip_detector': ('slip_detector', 'managed_slip_detector', 'slip_detector.yaml'),
}
#: the one-process executable running every node of NODES
PERCEPTION = 'perception'
MODES = ('separate', 'perception', 'managed')

#: launch argument -> parameter it overrides on both nodes when set (empty = params file)
SHARED_OVERRIDES = {'input_type': 'input_type', 'finger_frames': 'finger_frames',
                    'global_frames': 'global_frames'}
#: parameters whose launch argument is a comma-separated list
LIST_PARAMS = ('finger_frames', 'global_frames')

ARGUMENTS = [
    ('namespace', '', 'namespace of the nodes (e.g. left_hand)'),
    ('mode', 'separate', 'separate | perception (both nodes in one process) | managed '
     '(lifecycle nodes)'),
    ('enable_classifier', 'true', 'start the object classifier'),
    ('enable_slip_detector', 'true', 'start the slip detector'),
    ('autostart', 'false', 'mode:=managed: configure and activate the nodes at launch'),
    ('classifier_checkpoint', '', 'classifier checkpoint (.pt); empty = the params '
     'file\'s (by default the shipped models/objects.pt)'),
    ('slip_detector_checkpoint', '', 'slip detector checkpoint (.pt); empty = the params '
     'file\'s (by default the shipped models/slip.pt)'),
    ('input_type', '', 'events (PointCloud2 on events_topic) or frames (Float32MultiArray '
     'on frames_topic); empty = the params file\'s'),
    ('events_topic', 'tactile/events', 'the tactile driver\'s PointCloud2 event topic'),
    ('frames_topic', 'tactile/frames', 'the driver\'s dense frame topic (input_type:=frames)'),
    ('finger_frames', '', 'comma-separated header.frame_id of each finger\'s packets; '
     'empty = the params file\'s'),
    ('global_frames', '', 'comma-separated header.frame_id(s) whose packets carry global '
     'taxel indices (e.g. tactile_sensor_link); empty = the params file\'s'),
    ('log_level', 'info', 'log level of the nodes (debug, info, warn, error)'),
    ('use_sim_time', 'false', 'follow /clock (replay publish_clock:=true)'),
]


def _value(name: str, text: str):
    """A launch argument's text as the parameter value it sets."""
    if name in LIST_PARAMS:
        return [s.strip() for s in text.split(',') if s.strip()]
    return text


def _nodes(context, *args, **kwargs):
    """The node actions for the resolved launch arguments."""
    del args, kwargs
    arg = {name: LaunchConfiguration(name).perform(context) for name, _, _ in ARGUMENTS}
    mode = arg['mode']
    if mode not in MODES:
        raise RuntimeError(f'mode:={mode} is none of {", ".join(MODES)}')
    enabled = [n for n in NODES if arg[f'enable_{n}'].lower() == 'true']
    shared = {p: _value(p, arg[a]) for a, p in SHARED_OVERRIDES.items() if arg[a]}
    shared['use_sim_time'] = arg['use_sim_time'].lower() == 'true'
    common = dict(namespace=arg['namespace'], output='screen',
                  remappings=[('tactile/events', arg['events_topic']),
                              ('tactile/frames', arg['frames_topic'])])
    params = {n: LaunchConfiguration(f'{n}_params') for n in NODES}
    if mode == 'perception' and len(enabled) == len(NODES):
        ros_args = ['--log-level', arg['log_level']]
        for n in NODES:   # node-prefixed: each checkpoint reaches its node only
            if arg[f'{n}_checkpoint']:
                ros_args += ['-p', f'{n}:checkpoint:={arg[f"{n}_checkpoint"]}']
        return [Node(package='lsn_ros', executable=PERCEPTION,
                     parameters=[*params.values(), shared], ros_arguments=ros_args,
                     **common)]
    actions = []
    for n in enabled:
        plain, managed, _ = NODES[n]
        own = dict(shared, **({'checkpoint': arg[f'{n}_checkpoint']}
                              if arg[f'{n}_checkpoint'] else {}))
        kw = dict(common, name=n, parameters=[params[n], own],
                  ros_arguments=['--log-level', arg['log_level']])
        if mode != 'managed':
            actions.append(Node(package='lsn_ros', executable=plain, **kw))
            continue
        node = LifecycleNode(package='lsn_ros', executable=managed, **kw)
        actions.append(node)
        if arg['autostart'].lower() == 'true':
            actions += _autostart(node)
    return actions


def _autostart(node: LifecycleNode) -> list:
    """Configure ``node`` once it runs, activate it once it is inactive."""
    activate = EmitEvent(event=ChangeState(lifecycle_node_matcher=matches_action(node),
                                           transition_id=TRANSITION_ACTIVATE))
    return [RegisterEventHandler(OnStateTransition(target_lifecycle_node=node,
                                                   start_state='configuring',
                                                   goal_state='inactive',
                                                   entities=[activate])),
            EmitEvent(event=ChangeState(lifecycle_node_matcher=matches_action(node),
                                        transition_id=TRANSITION_CONFIGURE))]


def generate_launch_description() -> LaunchDescription:
    config = PathJoinSubstitution([FindPackageShare('lsn_ros'), 'config'])
    return LaunchDescription([
        *[DeclareLaunchArgument(name, default_value=default, description=desc)
          for name, default, desc in ARGUMENTS],
        DeclareLaunchArgument(
            'classifier_params',
            default_value=PathJoinSubstitution([config, 'classifier.yaml']),
            description='params file of the classifier'),
        DeclareLaunchArgument(
            'slip_detector_params',
            default_value=PathJoinSubstitution([config, 'slip_detector.yaml']),
            description='params file of the slip detector'),
        LogInfo(msg=['lsn_ros: mode ', LaunchConfiguration('mode'), ', namespace "',
                     LaunchConfiguration('namespace'), '"']),
        OpaqueFunction(function=_nodes),
    ])
