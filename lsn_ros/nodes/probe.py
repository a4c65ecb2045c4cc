"""A small rclpy helper node that drives and observes a running lsn_ros graph from plain
Python: the demo, ``lsn-ros bench live`` and the live tests use it (it keeps the rclpy
import inside ``lsn_ros/nodes``).

It runs in its own rclpy context on the given domain and spins in a background thread;
subscriptions record ``(receipt perf_counter, message)`` and ``/diagnostics`` statuses are
kept per node name.
"""
from __future__ import annotations

import subprocess
import sys
import threading
import time
from typing import Any, Callable

from diagnostic_msgs.msg import DiagnosticArray
import numpy as np
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from sensor_msgs.msg import PointCloud2

from lsn_ros.nodes.common import diagnostics_dict, latched_qos, output_qos


class Probe:
    """Drive/observe a graph.

    Args:
        name: node name.
        domain_id: ROS domain (None: the environment's).
    """

    def __init__(self, name: str = 'lsn_probe', domain_id: int | None = None):
        self.context = Context()
        kw = {} if domain_id is None else {'domain_id': int(domain_id)}
        rclpy.init(context=self.context, **kw)
        self.node = rclpy.create_node(name, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.lock = threading.Lock()
        self.received: dict[str, list[tuple[float, Any]]] = {}
        self.diagnostics: dict[str, dict[str, str]] = {}
        self._publishers: dict[tuple[str, Any], Any] = {}
        self._clients: dict[tuple[str, Any], Any] = {}
        self.node.create_subscription(DiagnosticArray, '/diagnostics', self._on_diag,
                                      output_qos(50))
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._spin, name=f'{name}_spin', daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        while not self._stop.is_set() and self.context.ok():
            try:
                self.executor.spin_once(timeout_sec=0.05)
            except Exception:  # noqa: BLE001 - an entity changed under the wait set
                if self._stop.is_set() or not self.context.ok():
                    break
                time.sleep(0.01)

    def call(self, srv_type: Any, name: str, request: Any, timeout: float = 20.0) -> Any:
        """Call a service (one client per service, kept for the probe's lifetime:
        destroying entities while the spin thread waits on them is not safe).

        Raises:
            TimeoutError: the service is not there or does not answer in ``timeout`` s.
        """
        key = (name, srv_type)
        if key not in self._clients:
            self._clients[key] = self.node.create_client(srv_type, name)
        cli = self._clients[key]
        if not cli.wait_for_service(timeout_sec=timeout):
            raise TimeoutError(f'service {name} not available')
        fut = cli.call_async(request)
        deadline = time.monotonic() + timeout
        while not fut.done() and time.monotonic() < deadline:
            time.sleep(0.005)
        if not fut.done():
            raise TimeoutError(f'service {name} did not answer within {timeout} s')
        return fut.result()

    def _on_diag(self, msg: DiagnosticArray) -> None:
        with self.lock:
            for st in msg.status:
                self.diagnostics[st.name.split(':', 1)[0]] = {
                    **diagnostics_dict(st), '_level': str(int.from_bytes(st.level, 'little')
                                                          if isinstance(st.level, bytes)
                                                          else st.level),
                    '_message': st.message, '_hardware_id': st.hardware_id,
                    '_t': str(time.perf_counter())}

    def subscribe(self, topic: str, msg_type: Any, *, latched: bool = False,
                  depth: int = 100, callback: Callable[[float, Any], None] | None = None
                  ) -> list[tuple[float, Any]]:
        """Record every message on ``topic``; return the (shared, growing) list."""
        rows: list[tuple[float, Any]] = []
        self.received[topic] = rows

        def cb(msg: Any) -> None:
            t = time.perf_counter()
            with self.lock:
                rows.append((t, msg))
            if callback is not None:
                callback(t, msg)
        qos = latched_qos(depth) if latched else output_qos(depth)
        self.node.create_subscription(msg_type, topic, cb, qos)
        return rows

    def publisher(self, topic: str, msg_type: Any, depth: int = 1000) -> Any:
        """A RELIABLE publisher; one per topic (reused: an already matched publisher
        does not have to wait for discovery again)."""
        key = (topic, msg_type)
        if key not in self._publishers:
            self._publishers[key] = self.node.create_publisher(msg_type, topic,
                                                               output_qos(depth))
        return self._publishers[key]

    def wait_for(self, predicate: Callable[[], bool], timeout: float, poll: float = 0.02
                 ) -> bool:
        """Wait until ``predicate()`` is true (checked under the lock) or ``timeout``."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            with self.lock:
                if predicate():
                    return True
            time.sleep(poll)
        with self.lock:
            return bool(predicate())

    def diag(self, node_name: str) -> dict[str, str]:
        with self.lock:
            return dict(self.diagnostics.get(node_name, {}))

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        self.executor.shutdown(timeout_sec=0.1)
        self.node.destroy_node()
        self.context.try_shutdown()


def events_msg(events: np.ndarray, stamp_ns: int, frame_id: str = 'finger_0') -> PointCloud2:
    """An rclpy PointCloud2 event packet (``msg_adapters`` encoding)."""
    from msg_adapters.pointcloud import events_to_pointcloud2
    from msg_adapters.types import rclpy_types
    return events_to_pointcloud2(events, rclpy_types(), frame_id=frame_id, stamp_ns=stamp_ns)


def serialized(msg: Any) -> bytes:
    """CDR bytes of a message (``publisher.publish(bytes)`` sends them as they are)."""
    from rclpy.serialization import serialize_message
    return serialize_message(msg)


def node_command(node: str, *ros_args: str) -> list[str]:
    """The command line of ``lsn-ros run <node> --ros-args ...`` with this interpreter."""
    cmd = [sys.executable, '-m', 'lsn_ros.cli', 'run', node]
    if ros_args:
        cmd += ['--ros-args', *ros_args]
    return cmd


def start_node(node: str, *ros_args: str, env: dict[str, str],
               log: Any = subprocess.DEVNULL) -> subprocess.Popen:
    """Start a node as its own process (like a real graph)."""
    return subprocess.Popen(node_command(node, *ros_args), env=env, stdout=log,
                            stderr=subprocess.STDOUT if log is not subprocess.DEVNULL
                            else subprocess.DEVNULL, start_new_session=True)


def stop_node(proc: subprocess.Popen, timeout: float = 10.0) -> int:
    """SIGINT (Ctrl-C) a node process and wait; SIGKILL only if it hangs."""
    import signal
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5)
    return proc.returncode
