"""``lsn_ros.plumbing``: the live path's plumbing (no ROS): the bounded queue, the latency
statistics, and that the modules a node imports at start-up load no torch."""
from __future__ import annotations

import json
import os
import subprocess
import sys
import threading

import numpy as np
import pytest

from lsn_ros import plumbing


def _modules_loaded_by(module: str, watched: tuple[str, ...]) -> list[str]:
    """Which of ``watched`` a fresh interpreter has in ``sys.modules`` after importing
    ``module``."""
    code = (f'import json, sys; import {module}; '
            f'print(json.dumps(sorted(m for m in {watched!r} if m in sys.modules)))')
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                         timeout=60, env=dict(os.environ))
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout)


@pytest.mark.parametrize('module', ['lsn_ros.plumbing', 'lsn_ros.ingest'])
def test_the_live_plumbing_imports_no_torch(module):
    assert _modules_loaded_by(module, ('torch', 'lsn_ros.engine')) == []


def test_the_nodes_shared_module_imports_no_torch():
    """nodes.common takes the queue, the latency statistics and the intake at module
    level; replay shares it and runs no model."""
    pytest.importorskip('rclpy')
    assert _modules_loaded_by('lsn_ros.nodes.common', ('torch', 'lsn_ros.engine')) == []


def test_drop_oldest_queue_is_bounded_counts_and_keeps_controls():
    q = plumbing.DropOldestQueue(4, droppable=lambda it: it[0] == 'packet')
    q.put(('control', 'start'))
    for i in range(1000):
        q.put(('packet', i))
    assert len(q) == 4 and q.dropped == 997
    items = [q.get(0) for _ in range(4)]
    assert items[0] == ('control', 'start'), 'controls are never dropped'
    assert [it[1] for it in items[1:]] == [997, 998, 999], 'the newest packets survive'
    assert q.get(0.01) is None


def test_drop_oldest_queue_close_wakes_consumer():
    q: plumbing.DropOldestQueue[int] = plumbing.DropOldestQueue(2)
    got = []
    th = threading.Thread(target=lambda: got.append(q.get(10.0)))
    th.start()
    q.close()
    th.join(2.0)
    assert not th.is_alive() and got == [None]


def test_latency_stats_percentiles():
    st = plumbing.LatencyStats(maxlen=100)
    assert np.isnan(st.percentiles_ms()[0])
    for i in range(1, 101):
        st.add(i * 1e-3)
    p50, p99 = st.percentiles_ms()
    assert p50 == pytest.approx(50.5) and p99 == pytest.approx(99.01)


def test_latency_stats_equal_np_percentile_over_the_last_maxlen_samples():
    rng = np.random.default_rng(0)
    for n in (1, 2, 7, 100, 4096, 10_000):
        st = plumbing.LatencyStats()
        v = rng.exponential(1e-3, n)
        for x in v:
            st.add(float(x))
        qs = (0, 50, 99, 99.9, 100)
        np.testing.assert_allclose(st.percentiles_ms(qs),
                                   np.percentile(v[-4096:], qs) * 1e3, rtol=1e-12)
        assert st.count == n
    st.clear()
    assert np.isnan(st.percentiles_ms((50,))[0])
