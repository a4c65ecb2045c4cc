"""Live graph: the managed (lifecycle) nodes driven over the real ``lifecycle_msgs`` services
(``~/change_state``, ``~/get_state``) by a client node in the same rclpy graph (real
Fast DDS, this session's domain): configure -> activate -> decisions flow -> deactivate
-> no output -> cleanup, and a configure that fails on a bad checkpoint."""
from __future__ import annotations

import gc
import time

import numpy as np
import pytest

from helpers import nodegraph  # noqa: I100 - test helper
from helpers.nodegraph import wait_until as _wait  # noqa: I100

pytestmark = pytest.mark.ros


def spinning(context, *nodes):
    """Spin ``nodes`` on ONE SingleThreadedExecutor thread, as the executables do
    (``main_for``). A MultiThreadedExecutor can build its wait set from another thread
    while a transition destroys a subscription's QoS event handler, and rclpy 7.1.6 then
    raises InvalidHandle in the spin thread."""
    return nodegraph.spinning(context, *nodes, threads=0)


def _call(node, srv_type, name: str, request, timeout: float = 30.0):
    cli = node.create_client(srv_type, name)
    assert cli.wait_for_service(timeout_sec=timeout), f'no service {name}'
    fut = cli.call_async(request)
    deadline = time.monotonic() + timeout
    while not fut.done() and time.monotonic() < deadline:
        time.sleep(0.005)
    assert fut.done(), f'{name} did not answer in {timeout} s'
    return fut.result()


def _change(client, node_name: str, transition_id: int) -> bool:
    from lifecycle_msgs.msg import Transition
    from lifecycle_msgs.srv import ChangeState
    req = ChangeState.Request(transition=Transition(id=transition_id))
    return bool(_call(client, ChangeState, f'/{node_name}/change_state', req).success)


def _state(client, node_name: str) -> str:
    from lifecycle_msgs.srv import GetState
    return _call(client, GetState, f'/{node_name}/get_state', GetState.Request()
                 ).current_state.label


def _packets(t0_ns: int, n: int, seed: int) -> list:
    """``n`` 1 ms event packets (global taxels of the 39-taxel sensor) from ``t0_ns``."""
    from msg_adapters.events import make_events

    from lsn_ros.nodes.probe import events_msg
    rng = np.random.default_rng(seed)
    out = []
    for k in range(n):
        t = t0_ns + k * 1_000_000
        times = t + np.sort(rng.integers(0, 1_000_000, 30))
        out.append(events_msg(make_events(times, rng.integers(0, 39, 30),
                                          rng.integers(0, 2, 30)), t, frame_id='tactile'))
    return out


def test_slip_detector_lifecycle_over_services(rclpy_context):
    """configure loads the model (inactive: no output), activate makes decisions flow,
    deactivate stops them and keeps the model, cleanup frees it."""
    from diagnostic_msgs.msg import DiagnosticArray
    from lifecycle_msgs.msg import Transition
    import rclpy
    from rclpy.parameter import Parameter
    from sensor_msgs.msg import PointCloud2
    from std_msgs.msg import Float32

    from lsn_ros.nodes.common import diagnostics_dict, output_qos
    from lsn_ros.nodes.managed import ManagedSlipDetectorNode
    node = ManagedSlipDetectorNode(context=rclpy_context, parameter_overrides=[
        Parameter('diagnostics_period_s', value=0.1), Parameter('stride', value=10)])
    client = rclpy.create_node('lifecycle_client', context=rclpy_context)
    probs: list[float] = []
    diag: dict[str, dict[str, str]] = {}
    client.create_subscription(Float32, '/slip_detector/slip_probability',
                               lambda m: probs.append(m.data), output_qos(1000))
    client.create_subscription(
        DiagnosticArray, '/diagnostics',
        lambda m: diag.update({'last': diagnostics_dict(m.status[0])}), output_qos(10))
    pub = client.create_publisher(PointCloud2, '/tactile/events', output_qos(1000))
    with spinning(rclpy_context, node, client):
        assert _state(client, 'slip_detector') == 'unconfigured'
        assert node.engine is None
        assert _change(client, 'slip_detector', Transition.TRANSITION_CONFIGURE)
        assert _state(client, 'slip_detector') == 'inactive' and node.engine is not None
        assert _wait(lambda: diag.get('last', {}).get('lifecycle_state') == 'inactive', 5)
        assert diag['last']['model'] != '?'
        assert pub.get_subscription_count() == 0, 'inactive: no input subscription'

        assert _change(client, 'slip_detector', Transition.TRANSITION_ACTIVATE)
        # active: the heap of the loaded model is frozen out of the cyclic collector
        assert gc.get_freeze_count() > 10_000
        assert _wait(lambda: pub.get_subscription_count() >= 1, 10)
        for msg in _packets(10**9, 400, seed=0):
            pub.publish(msg)
        assert _wait(lambda: len(probs) >= 20, 20), f'{len(probs)} decisions while active'

        assert _change(client, 'slip_detector', Transition.TRANSITION_DEACTIVATE)
        assert _state(client, 'slip_detector') == 'inactive'
        assert node.engine is not None, 'deactivate keeps the model'
        time.sleep(0.3)
        n = len(probs)
        assert _wait(lambda: pub.get_subscription_count() == 0, 5)
        for msg in _packets(2 * 10**9, 400, seed=1):
            pub.publish(msg)
        time.sleep(1.0)
        assert len(probs) == n, 'decisions published while inactive'

        assert _change(client, 'slip_detector', Transition.TRANSITION_CLEANUP)
        assert _state(client, 'slip_detector') == 'unconfigured'
        assert node.engine is None, 'cleanup frees the model'
        assert gc.get_freeze_count() == 0, 'cleanup gives the collector its heap back'
        assert not [t for t, _ in client.get_publisher_names_and_types_by_node(
            'slip_detector', '/') if t == '/slip_detector/slip_probability']


def test_failed_configure_stays_unconfigured_with_the_reason(rclpy_context, tmp_path):
    """A checkpoint that does not exist: configure answers success=False, the node stays
    unconfigured, and /diagnostics says why (WARN, configure_error)."""
    from diagnostic_msgs.msg import DiagnosticArray
    from lifecycle_msgs.msg import Transition
    import rclpy
    from rclpy.parameter import Parameter

    from lsn_ros.nodes.common import diagnostics_dict, output_qos
    from lsn_ros.nodes.managed import ManagedClassifierNode
    bad = tmp_path / 'missing.pt'
    node = ManagedClassifierNode(context=rclpy_context, parameter_overrides=[
        Parameter('checkpoint', value=str(bad)), Parameter('diagnostics_period_s', value=0.1)])
    client = rclpy.create_node('lifecycle_client', context=rclpy_context)
    diag: dict[str, tuple[int, str, dict[str, str]]] = {}

    def on_diag(m: DiagnosticArray) -> None:
        st = m.status[0]
        level = int.from_bytes(st.level, 'little') if isinstance(st.level, bytes) else st.level
        diag['last'] = (int(level), st.message, diagnostics_dict(st))
    client.create_subscription(DiagnosticArray, '/diagnostics', on_diag, output_qos(10))
    with spinning(rclpy_context, node, client):
        assert not _change(client, 'classifier', Transition.TRANSITION_CONFIGURE)
        assert _state(client, 'classifier') == 'unconfigured'
        assert node.engine is None
        assert str(bad) in node.configure_error
        assert _wait(lambda: bool(diag.get('last', (0, '', {}))[2].get('configure_error')), 5)
        level, message, values = diag['last']
        assert level == 1 and message.startswith('configure failed') and str(bad) in message
        assert values['lifecycle_state'] == 'unconfigured'
        # the checkpoint is read-only, so a bad one stays bad: configure fails again
        assert not _change(client, 'classifier', Transition.TRANSITION_CONFIGURE)


def test_managed_executable_runs_the_lifecycle_and_exits_on_shutdown(domain_id, tmp_path):
    """``lsn-ros run managed_slip_detector`` as its own process: configure and activate
    over the services, /diagnostics says ``active``, and the shutdown transition ends the
    process cleanly (exit 0, no traceback)."""
    from lifecycle_msgs.msg import Transition
    from lifecycle_msgs.srv import ChangeState, GetState

    from lsn_ros import rosenv
    from lsn_ros.nodes.probe import Probe, start_node, stop_node
    log_path = tmp_path / 'managed.log'
    probe = Probe('lifecycle_probe', domain_id)
    with open(log_path, 'w') as log:
        proc = start_node('managed_slip_detector', '-p', 'diagnostics_period_s:=0.2',
                          env=rosenv.loopback_env(domain_id), log=log)
        try:
            def change(tid: int) -> bool:
                req = ChangeState.Request(transition=Transition(id=tid))
                return probe.call(ChangeState, '/slip_detector/change_state', req,
                                  timeout=60.0).success
            assert change(Transition.TRANSITION_CONFIGURE), log_path.read_text()[-2000:]
            assert change(Transition.TRANSITION_ACTIVATE)
            assert probe.call(GetState, '/slip_detector/get_state', GetState.Request()
                              ).current_state.label == 'active'
            assert probe.wait_for(lambda: probe.diagnostics.get('slip_detector', {}).get(
                'lifecycle_state') == 'active', 10.0), probe.diag('slip_detector')
            assert change(Transition.TRANSITION_ACTIVE_SHUTDOWN)
            rc = proc.wait(timeout=20)
        finally:
            probe.close()
            stop_node(proc)
    text = log_path.read_text()
    assert rc == 0 and 'Traceback' not in text, text[-2000:]
