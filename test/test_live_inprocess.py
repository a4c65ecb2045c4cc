"""Live graph: a classifier node inside the test process (its own rclpy context on this
session's domain, real Fast DDS between two nodes): dense Float32MultiArray frames through
send-on-delta, auto grasp windows and the ~/reset service."""
from __future__ import annotations

import time

import numpy as np
import pytest

from helpers.nodegraph import spinning, wait_until as _wait  # noqa: I100 - test helper

pytestmark = pytest.mark.ros


@pytest.fixture
def frames_classifier(rclpy_context):
    from rclpy.parameter import Parameter

    from lsn_ros.nodes.classifier import ClassifierNode
    node = ClassifierNode(context=rclpy_context, parameter_overrides=[
        Parameter('input_type', value='frames'), Parameter('frame_delta', value=0.1),
        Parameter('grasp_mode', value='auto'), Parameter('auto_min_events', value=3),
        Parameter('auto_idle_s', value=5.0), Parameter('publish_every', value=1)])
    driver = __import__('rclpy').create_node('frames_driver', context=rclpy_context)
    with spinning(rclpy_context, node, driver):
        yield node, driver


def test_frames_become_events_windows_open_and_reset_closes_them(frames_classifier):
    from msg_adapters.frames import frame_to_multiarray
    from msg_adapters.types import rclpy_types
    from std_msgs.msg import Float32MultiArray, String
    from std_srvs.srv import Trigger
    node, driver = frames_classifier
    qos = 10
    finals, running = [], []
    driver.create_subscription(String, '/classifier/final_class',
                               lambda m: finals.append(m.data), qos)
    driver.create_subscription(String, '/classifier/object_class',
                               lambda m: running.append(m.data), qos)
    pub = driver.create_publisher(Float32MultiArray, 'tactile/frames', qos)
    assert _wait(lambda: pub.get_subscription_count() >= 1, 20.0)
    L = node.n_taxels
    types = rclpy_types()
    rng = np.random.default_rng(0)
    cli = driver.create_client(Trigger, '/classifier/reset')
    assert cli.wait_for_service(timeout_sec=20.0)
    # A pressure ramp on a footprint of taxels, 1 ms frames for ~0.1 s. Frames carry no
    # stamp (receipt time is theirs), so the burst is kept short: the checkpoint's window
    # is 200 bins = 4 s, and a slow, loaded machine must not fill it before the reset.
    foot = rng.random(L) < 0.4
    for k in range(100):
        frame = np.where(foot, np.minimum(k / 15.0, 5.0), 0.0) + rng.normal(0, 0.01, L)
        pub.publish(frame_to_multiarray(frame.astype(np.float32), types))
        time.sleep(0.001)
    assert _wait(lambda: len(running) > 0, 20.0), 'no running decision during the grasp'
    assert node.events_total > 100, 'send-on-delta produced no events'
    assert node.windows == 1 and node.engine.active, 'the first burst opens one window'
    fut = cli.call_async(Trigger.Request())
    assert _wait(fut.done, 20.0) and fut.result().success
    assert _wait(lambda: len(finals) == 1, 20.0), 'reset closes the window with a decision'
    assert finals[0] in node.classes
    # bad frames are counted under their reason; the node keeps serving
    bad = frame_to_multiarray(np.full(L, np.nan, np.float32), types)
    pub.publish(bad)
    short = frame_to_multiarray(np.zeros(L - 1, np.float32), types)
    pub.publish(short)
    assert _wait(lambda: node.invalid['non_finite'] == 1 and
                 node.invalid['size_mismatch'] == 1, 20.0), dict(node.invalid)
    # decisions the engine refuses (NaN/Inf scores, test_checkpoint.py drives
    # the engines into it) are node faults: counted in /diagnostics, the period WARNs
    node.health()  # start a fresh diagnostics period
    with node._engine_lock:
        node.engine.invalid['non_finite_scores'] += 1
    assert node.health_counters()['decisions_refused.non_finite_scores'] == 1
    level, message, _ = node.health()
    assert level == 1 and '1 decisions_refused.non_finite_scores' in message, message


def test_spin_until_done_keeps_no_callback_per_executed_callback(rclpy_context):
    """The nodes' main loop spins until their ``done`` future: rclpy's own
    spin_until_future_complete adds one done callback to the future per executed
    callback and never removes it (a 1 kHz slip detector grew ~0.3 MB/s); ours adds
    none, however many callbacks run."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.task import Future

    from lsn_ros.nodes.common import spin_until_done
    node = rclpy.create_node('spin_probe', context=rclpy_context)
    ex = SingleThreadedExecutor(context=rclpy_context)
    ex.add_node(node)
    done, ticks = Future(), []

    def tick():
        ticks.append(len(done._callbacks))   # done callbacks pending on the future
        if len(ticks) == 200:
            done.set_result(True)
    node.create_timer(0.001, tick)
    try:
        spin_until_done(ex, done)
        assert len(ticks) >= 200
        assert max(ticks) <= 1, max(ticks)   # rclpy's own loop: ~200 by the last tick
    finally:
        ex.shutdown(timeout_sec=0.1)
        node.destroy_node()


def test_a_callback_failing_because_the_context_shut_down_ends_the_spin_cleanly(
        domain_id):
    """SIGINT shuts the context down while a timer callback runs; its publish then
    raises (publisher's context is invalid). spin_until_done returns as on any
    shutdown (the node exits 0, no traceback); the same error while the context is
    valid propagates."""
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.task import Future
    from std_msgs.msg import Bool

    from lsn_ros.nodes.common import spin_until_done
    for shut_first in (True, False):
        ctx = Context()
        rclpy.init(context=ctx, domain_id=domain_id)
        node = rclpy.create_node('shutdown_probe', context=ctx)
        pub = node.create_publisher(Bool, 'shutdown_probe/out', 1)
        ex = SingleThreadedExecutor(context=ctx)
        ex.add_node(node)

        def tick(shut_first=shut_first, ctx=ctx, pub=pub):
            if shut_first:
                ctx.shutdown()          # what the SIGINT handler does
                pub.publish(Bool())     # raises: the context is invalid
            raise RuntimeError('a bug in a callback')
        node.create_timer(0.01, tick)
        try:
            if shut_first:
                spin_until_done(ex, Future())
                assert not ctx.ok()
            else:
                with pytest.raises(RuntimeError, match='a bug'):
                    spin_until_done(ex, Future())
        finally:
            ex.shutdown(timeout_sec=0.1)
            node.destroy_node()
            rclpy.try_shutdown(context=ctx)


def test_a_fault_counted_while_diagnostics_publish_warns_in_the_row_showing_it(
        frames_classifier, monkeypatch):
    """A QoS event or a drop can be counted by another callback while the diagnostics
    timer builds its row. The row's level and its counters must come from one snapshot:
    a row that shows a counter higher than the row before it is WARN."""
    node, _ = frames_classifier
    rows = []
    monkeypatch.setattr(node._diag_pub, 'publish', lambda arr: rows.append(arr.status[0]))
    reads = {'n': 0}
    real = type(node).health_counters

    def counters(self):
        reads['n'] += 1   # the fault lands after the 2nd read: while the 1st row is built
        c = real(self)
        c['qos_incompatible'] = int(reads['n'] > 2)
        return c
    monkeypatch.setattr(type(node), 'health_counters', counters)
    node.restart_health_period()
    for _ in range(3):
        node.publish_diagnostics()
    seen = [int({kv.key: kv.value for kv in st.values}['qos_incompatible']) for st in rows]
    levels = [int.from_bytes(st.level, 'little') if isinstance(st.level, bytes)
              else int(st.level) for st in rows]
    assert seen[-1] == 1, seen
    for i, (v, lv) in enumerate(zip(seen, levels)):
        if v > (seen[i - 1] if i else 0):
            assert lv == 1, (seen, levels)


def test_an_event_node_sets_its_state_at_construction_and_times_the_engine_as_it_is(
        rclpy_context):
    """Construction sets every attribute of the node; bringing it up (input path,
    subscription, diagnostics, worker) adds none. The engine is timed through
    ``engine_push``, not by replacing its ``push``."""
    from lsn_ros.data.layout import neutouch
    from lsn_ros.nodes.common import EventNode

    class Engine:
        def push(self, events, stamp_ns=None):
            time.sleep(0.002)
            return []

    class Bare(EventNode):
        def load_model(self):
            self.engine = Engine()
            return neutouch(fingers=1)

    node = Bare('bare_event_node', (), context=rclpy_context)
    try:
        before = set(vars(node))
        node.bring_up()
        assert set(vars(node)) - before == set()
        assert node.n_taxels == 39
        assert 'push' not in vars(node.engine), 'engine.push is the engine\'s own'
        node._engine_s = 0.0
        assert node.engine_push(np.zeros(0), None) == []
        assert node._engine_s >= 0.002
    finally:
        node.shutdown()
        node.destroy_node()
