"""Live graph: ``lsn_ros.nodes.pump``, a subscription taken on a thread of its own, on a real
rclpy graph (Fast DDS on loopback, this session's domain): every message arrives in order
on the pump thread and none through the executor, the executor's wait set does not wake
for them, the subscription's QoS events are served, and stopping or destroying ends the
thread."""
from __future__ import annotations

import threading
import time

import pytest

from helpers.nodegraph import spinning, wait_until  # noqa: I100 - test helper

pytestmark = pytest.mark.ros


class _Counting:
    """The executor's ``_rclpy`` module with a ``WaitSet`` that counts its waits."""

    def __init__(self, real):
        self.real, self.waits = real, 0

    def __getattr__(self, name):
        return getattr(self.real, name)

    def WaitSet(self, *args):   # noqa: N802 - the pybind class name
        outer, ws = self, self.real.WaitSet(*args)

        class _WS:
            def __getattr__(self, name):
                return getattr(ws, name)

            def wait(self, timeout_ns):
                outer.waits += 1
                return ws.wait(timeout_ns)
        return _WS()


def _pumped(node, topic, qos, got, threads=None, **kw):
    from std_msgs.msg import Int32

    from lsn_ros.nodes.pump import OwnThreadGroup, SubscriptionPump

    def on_message(msg, info):
        got.append(msg.data)
        if threads is not None:
            threads.add(threading.current_thread().name)
    sub = node.create_subscription(Int32, topic, lambda m: pytest.fail('executor ran it'),
                                   qos, callback_group=OwnThreadGroup(), **kw)
    errors = []
    pump = SubscriptionPump(sub, node.context, on_message, errors.append, 'test_pump')
    return sub, pump, errors


def test_messages_arrive_in_order_on_the_pump_thread_and_the_executor_sleeps(
        rclpy_context, monkeypatch):
    import rclpy
    import rclpy.executors as executors
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from std_msgs.msg import Int32
    counting = _Counting(executors._rclpy)
    monkeypatch.setattr(executors, '_rclpy', counting)
    node = rclpy.create_node('pumped', context=rclpy_context)
    driver = rclpy.create_node('driver', context=rclpy_context)
    got, threads = [], set()
    qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.BEST_EFFORT)
    sub, pump, errors = _pumped(node, 'numbers', qos, got, threads)
    pub = driver.create_publisher(Int32, 'numbers', qos)
    with spinning(rclpy_context, node, driver, threads=0):
        pump.start()
        assert wait_until(lambda: pub.get_subscription_count() >= 1, 20.0)
        assert wait_until(lambda: sub.get_publisher_count() >= 1, 20.0)
        waits0 = counting.waits
        for k in range(500):   # a sensor's pace: 1 kHz
            pub.publish(Int32(data=k))
            time.sleep(0.001)
        assert wait_until(lambda: len(got) >= 500, 20.0), len(got)
        waits = counting.waits - waits0
        pump.stop()
    assert got == list(range(500)) and pump.taken == 500 and not errors
    assert threads == {'test_pump'}
    # the executor wakes for its own timeouts (0.05 s) and guards, not for the messages:
    # with the subscription's QoS events in its wait set it woke 1270 times for these 500
    # best-effort messages (rmw_fastrtps wakes a wait on events for every message)
    assert waits < 250, f'the executor woke {waits} times for 500 messages'


def test_incompatible_qos_event_is_served_on_the_pump_thread(rclpy_context):
    import rclpy
    from rclpy.event_handler import SubscriptionEventCallbacks
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from std_msgs.msg import Int32
    node = rclpy.create_node('pumped_qos', context=rclpy_context)
    driver = rclpy.create_node('driver_qos', context=rclpy_context)
    events, where = [], []

    def on_incompatible(ev):
        events.append(ev)
        where.append(threading.current_thread().name)
    got = []
    reliable = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
    callbacks = SubscriptionEventCallbacks(incompatible_qos=on_incompatible)
    _, pump, errors = _pumped(node, 'strict', reliable, got, event_callbacks=callbacks)
    with spinning(rclpy_context, node, driver, threads=0):
        pump.start()
        driver.create_publisher(Int32, 'strict', QoSProfile(
            depth=10, reliability=ReliabilityPolicy.BEST_EFFORT))
        assert wait_until(lambda: events, 20.0), 'no incompatible-QoS event'
        pump.stop()
    assert where[0] == 'test_pump' and events[0].total_count >= 1 and not errors


def test_stop_ends_the_thread_and_a_destroyed_subscription_ends_it_too(rclpy_context):
    import rclpy
    from rclpy.qos import QoSProfile
    node = rclpy.create_node('pumped_stop', context=rclpy_context)
    got = []
    _, pump, _ = _pumped(node, 'a', QoSProfile(depth=10), got)
    pump.start()
    pump.stop(timeout_s=2.0)
    assert not pump._thread.is_alive(), 'stop() left the pump thread running'
    assert pump.ended == '', 'a stopped pump did not end on its own'
    sub, pump, _ = _pumped(node, 'b', QoSProfile(depth=10), got)
    pump.start()
    node.destroy_subscription(sub)
    assert wait_until(lambda: not pump._thread.is_alive(), 5.0), \
        'the pump outlived its subscription'
    assert 'destroyed' in pump.ended
    pump.stop()
    node.destroy_node()


def test_a_callback_error_is_reported_and_the_pump_goes_on(rclpy_context):
    import rclpy
    from rclpy.qos import QoSProfile
    from std_msgs.msg import Int32

    from lsn_ros.nodes.pump import OwnThreadGroup, SubscriptionPump
    node = rclpy.create_node('pumped_err', context=rclpy_context)
    driver = rclpy.create_node('driver_err', context=rclpy_context)
    got, errors = [], []

    def on_message(msg, info):
        if msg.data == 3:
            raise ValueError('bad message')
        got.append(msg.data)
    qos = QoSProfile(depth=100)
    sub = node.create_subscription(Int32, 'e', lambda m: None, qos,
                                   callback_group=OwnThreadGroup())
    pump = SubscriptionPump(sub, node.context, on_message, errors.append, 'test_pump')
    pub = driver.create_publisher(Int32, 'e', qos)
    with spinning(rclpy_context, node, driver, threads=0):
        pump.start()
        assert wait_until(lambda: sub.get_publisher_count() >= 1, 20.0)
        for k in range(6):
            pub.publish(Int32(data=k))
        assert wait_until(lambda: len(got) >= 5, 20.0), got
        pump.stop()
    assert got == [0, 1, 2, 4, 5]
    assert len(errors) == 1 and isinstance(errors[0], ValueError)


@pytest.mark.parametrize('own', [True, False])
def test_slip_detector_decides_the_same_with_or_without_its_input_thread(rclpy_context, own):
    import numpy as np
    import rclpy
    from rclpy.parameter import Parameter
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import PointCloud2
    from std_msgs.msg import Float32

    from lsn_ros import engine as eng
    from lsn_ros.checkpoint import load_checkpoint
    from lsn_ros.nodes.probe import events_msg
    from lsn_ros.nodes.slip_detector import SlipDetectorNode
    from msg_adapters.events import make_events
    from msg_adapters.pointcloud import pointcloud2_to_events
    node = SlipDetectorNode(context=rclpy_context, parameter_overrides=[
        Parameter('input_thread', value=own), Parameter('input_reliable', value=True),
        Parameter('inline_decisions', value=False)])
    driver = rclpy.create_node('slip_driver', context=rclpy_context)
    rng = np.random.default_rng(3)
    msgs = []
    for k in range(300):
        t0 = 10**12 + k * 1_000_000
        t = t0 + np.sort(rng.integers(0, 1_000_000, 40))
        msgs.append(events_msg(make_events(t, rng.integers(0, 39, 40), rng.integers(0, 2, 40)),
                               t0, frame_id='finger0'))
    probs = []
    qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
    driver.create_subscription(Float32, '/slip_detector/slip_probability',
                               lambda m: probs.append(m.data), qos)
    pub = driver.create_publisher(PointCloud2, 'tactile/events', qos)
    with spinning(rclpy_context, node, driver, threads=0):
        assert wait_until(lambda: pub.get_subscription_count() >= 1, 20.0)
        assert wait_until(lambda: node._input_sub.get_publisher_count() >= 1, 20.0)
        for m in msgs:
            pub.publish(m)
            time.sleep(0.0005)
        ck = load_checkpoint(node.checkpoint_path)
        ref = eng.SlipEngine(ck.model, list(ck.classes), ck.binning,
                             stride=node.config.stride, decision=node.config.decision,
                             lag_ns=node.engine._binner.lag_ns)
        want = []
        for k, m in enumerate(msgs):   # the same packets through the engine, no ROS
            ev = pointcloud2_to_events(m, n_taxels=39)
            want += [d.probability for d in ref.push(ev, 10**12 + k * 1_000_000)]
        assert len(want) > 100
        assert wait_until(lambda: len(probs) >= len(want), 30.0), (len(probs), len(want))
        diag_thread = node.input_diagnostic_values()
    assert dict(diag_thread)['input_thread'] == ('own' if own else 'executor')
    assert node.packets == 300 and node.invalid.total() == 0
    np.testing.assert_array_equal(np.float32(probs), np.float32(want))


def test_a_process_that_exits_with_a_running_pump_exits_cleanly(domain_id, tmp_path):
    """Python ends daemon threads at exit; one ended inside rcl's wait aborts the process
    ("terminate called without an active exception"): the pumps are stopped first."""
    import os
    import subprocess
    import sys
    script = tmp_path / 'leave.py'
    script.write_text(
        'import rclpy\n'
        'from rclpy.context import Context\n'
        'from lsn_ros.nodes.slip_detector import SlipDetectorNode\n'
        'ctx = Context()\n'
        f'rclpy.init(context=ctx, domain_id={domain_id})\n'
        'node = SlipDetectorNode(context=ctx)\n'
        'print("leaving", node._pump is not None, flush=True)\n')
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    proc = subprocess.run([sys.executable, str(script)], capture_output=True, text=True,
                          timeout=120, env=env)
    assert proc.returncode == 0 and 'leaving True' in proc.stdout, proc.stderr[-2000:]
    assert 'terminate called' not in proc.stderr, proc.stderr[-2000:]


def test_a_node_whose_input_thread_ended_says_so_in_its_health(rclpy_context):
    from lsn_ros.nodes.slip_detector import SlipDetectorNode
    node = SlipDetectorNode(context=rclpy_context)
    try:
        assert node.health()[0] == 0
        node.destroy_subscription(node._input_sub)     # the pump's subscription goes away
        assert wait_until(lambda: bool(node._pump.ended), 5.0)
        level, message, _ = node.health()
        assert level == 1 and 'input thread ended' in message, message
        assert 'restart the node' in message
    finally:
        node.destroy_node()
