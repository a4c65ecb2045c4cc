"""Nodes for the live-graph tests: node processes started on this session's domain,
awaited until each publishes /diagnostics, and stopped with a clean Ctrl-C checked (exit
code 0, no traceback in its log); and in-process nodes spun by an executor thread."""
from __future__ import annotations

from contextlib import contextmanager
from pathlib import Path
import threading
import time
from typing import Any, Callable, Iterator, Mapping, Sequence

import pytest


@contextmanager
def running_nodes(specs: Mapping[str, Sequence[str]], env: dict[str, str], logdir: Path,
                  probe: Any, timeout: float = 90.0,
                  executables: Mapping[str, str] | None = None
                  ) -> Iterator[tuple[dict[str, Any], dict[str, Path]]]:
    """Start one node process per ``specs`` entry (name -> ``--ros-args`` list; the
    executable is ``executables.get(name, name)``) and yield ``(procs, logs)`` once the
    probe has seen every node's diagnostics; on exit close the probe, SIGINT the nodes
    and assert each exited 0 without a traceback."""
    from lsn_ros.nodes.probe import start_node, stop_node
    procs: dict[str, Any] = {}
    logs: dict[str, Path] = {}
    files = []
    try:
        for name, args in specs.items():
            logs[name] = logdir / f'{name}.log'
            files.append(open(logs[name], 'w'))
            procs[name] = start_node((executables or {}).get(name, name), *args, env=env,
                                     log=files[-1])
        if not probe.wait_for(lambda: all(n in probe.diagnostics for n in specs), timeout):
            pytest.fail('nodes did not start: ' + ' | '.join(
                f'{n} rc={p.poll()}: {logs[n].read_text()[-1500:]}' for n, p in procs.items()))
        yield procs, logs
    finally:
        probe.close()
        codes = {n: stop_node(p) for n, p in procs.items()}
        for f in files:
            f.close()
    for n, rc in codes.items():  # clean Ctrl-C
        text = logs[n].read_text()
        assert rc == 0, f'{n} exited {rc} on SIGINT:\n{text[-2000:]}'
        assert 'Traceback' not in text, text[-2000:]


@contextmanager
def spinning(context: Any, *nodes: Any, threads: int = 2) -> Iterator[Any]:
    """Spin in-process ``nodes`` (lsn_ros nodes and plain driver nodes) on a
    ``MultiThreadedExecutor`` of ``threads`` threads (0: one ``SingleThreadedExecutor``,
    as the executables spin) in a background thread; on exit stop the thread, stop the
    lsn_ros nodes' workers (``shutdown()``), shut the executor down and destroy every
    node. Yields the executor."""
    from rclpy.executors import MultiThreadedExecutor, SingleThreadedExecutor
    ex = SingleThreadedExecutor(context=context) if threads == 0 else \
        MultiThreadedExecutor(num_threads=threads, context=context)
    for n in nodes:
        ex.add_node(n)
    stop = threading.Event()

    def spin() -> None:
        while not stop.is_set() and context.ok():
            ex.spin_once(timeout_sec=0.05)
    th = threading.Thread(target=spin, daemon=True)
    th.start()
    try:
        yield ex
    finally:
        stop.set()
        th.join(2.0)
        for n in nodes:
            if hasattr(n, 'shutdown'):
                n.shutdown()
        ex.shutdown(timeout_sec=0.1)
        for n in nodes:
            n.destroy_node()


def wait_until(pred: Callable[[], Any], timeout: float, poll_s: float = 0.02) -> bool:
    """Poll ``pred`` every ``poll_s`` until it is true or ``timeout`` (s) passed; its truth
    at the end."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if pred():
            return True
        time.sleep(poll_s)
    return bool(pred())
