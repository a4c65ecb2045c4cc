"""``lsn-ros bench live``: the live nodes through real Fast DDS on loopback.

Starts ``classifier`` (auto grasp windows) and ``slip_detector`` as their own processes
(default models unless ``--objects-ckpt`` / ``--slip-ckpt``), on a domain id of our own
with ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``, and publishes synthetic event packets
(PointCloud2, ``msg_adapters`` encoding) at controlled rates:

1. **latency**: grasp-like bursts at ``--latency-rate`` events/s in 1 ms packets; each node
   measures its decision latency from packet receipt (subscription callback) to publish
   and reports p50/p99 in ``/diagnostics``.
2. **throughput**: increasing event rates in ``--packet-ms`` packets; a level is
   *sustained* when every packet sent was received and processed, none was dropped by the
   bounded queue, and the node caught up within ``--drain-s`` after the level ended.

Everything shares the CPU with the publisher (this process): on a 2-core machine with
other jobs the numbers are pessimistic. Goals (issue 6): slip p99 <= 2 ms, class p99 <= 10
ms, >= 1e6 events/s.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import time
from typing import Any

import numpy as np

GOALS = {'slip_p99_ms': 2.0, 'class_p99_ms': 10.0, 'events_per_s': 1e6}
NODES = ('classifier', 'slip_detector')


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument('--objects-ckpt', default='', help='classifier checkpoint (default: '
                   'the shipped models/objects.pt)')
    p.add_argument('--slip-ckpt', default='', help='slip checkpoint (default models/slip.pt)')
    p.add_argument('--latency-s', type=float, default=6.0, help='latency phase length (s)')
    p.add_argument('--latency-rate', type=float, default=2e5,
                   help='events/s during the latency phase')
    p.add_argument('--levels', type=float, nargs='+',
                   default=[2.5e5, 5e5, 1e6, 2e6, 4e6, 8e6],
                   help='event rates (events/s) of the throughput phase')
    p.add_argument('--level-s', type=float, default=2.0, help='seconds per level')
    p.add_argument('--packet-ms', type=float, default=10.0,
                   help='packet period of the throughput phase (ms)')
    p.add_argument('--drain-s', type=float, default=1.0,
                   help='a level is sustained if the node caught up within this long')
    p.add_argument('--json', default='', help='write the results here')
    p.add_argument('--log-dir', default='', help='keep the node logs here')


class _Stream:
    """Synthetic event packets with increasing stamps (random taxels / polarities)."""

    def __init__(self, n_taxels: int, seed: int = 0):
        self.rng = np.random.default_rng(seed)
        self.n_taxels = n_taxels
        self.t_ns = 1_000_000_000

    def packet(self, n_events: int, period_ns: int) -> Any:
        from msg_adapters.events import make_events
        from lsn_ros.nodes.probe import events_msg
        t = self.t_ns + np.sort(self.rng.integers(0, period_ns, n_events))
        ev = make_events(t, self.rng.integers(0, self.n_taxels, n_events),
                         self.rng.integers(0, 2, n_events))
        msg = events_msg(ev, self.t_ns)
        self.t_ns += period_ns
        return msg

    def gap(self, seconds: float) -> None:
        self.t_ns += int(seconds * 1e9)


def _n_taxels(path: str, task: str) -> int:
    from lsn_ros import engine
    from lsn_ros.checkpoint import read_raw
    raw = read_raw(engine.resolve_checkpoint(path, task))
    return int(raw['model']['kwargs']['n_locations'])


def _window_s(path: str) -> float:
    from lsn_ros import engine
    from lsn_ros.checkpoint import read_raw
    raw = read_raw(engine.resolve_checkpoint(path, 'objects'))
    kw, b = raw['model']['kwargs'], raw['binning']
    return kw['n_steps'] * b['bin_duration_s']


def _send_paced(pub: Any, msgs_fn: Any, n: int, period_s: float) -> float:
    """Publish ``n`` packets from ``msgs_fn()`` every ``period_s``; return wall time."""
    t0 = time.perf_counter()
    for i in range(n):
        msg = msgs_fn()
        due = t0 + i * period_s
        d = due - time.perf_counter()
        if d > 0:
            time.sleep(d)
        pub.publish(msg)
    return time.perf_counter() - t0


def run(args: argparse.Namespace) -> int:
    from lsn_ros import rosenv
    from lsn_ros.nodes.probe import Probe, start_node, stop_node
    from sensor_msgs.msg import PointCloud2

    domain = rosenv.isolate_this_process()
    env = rosenv.loopback_env(domain)
    n_taxels = _n_taxels(args.objects_ckpt, 'objects')
    if _n_taxels(args.slip_ckpt, 'slip') != n_taxels:
        print('bench live: the two checkpoints serve different sensors; give matching ones')
        return 2
    grasp_s = _window_s(args.objects_ckpt)
    common = ['-p', 'diagnostics_period_s:=0.25', '-p', 'input_depth:=2000',
              '-p', 'max_queue_packets:=2000']
    logs = {}
    procs = {}
    def ck(path: str) -> list[str]:
        return ['-p', f'checkpoint:={path}'] if path else []
    for node, extra in (('classifier', ck(args.objects_ckpt) + [
                            '-p', 'grasp_mode:=auto', '-p', 'auto_idle_s:=0.2']),
                        ('slip_detector', ck(args.slip_ckpt))):
        log = subprocess.DEVNULL
        if args.log_dir:
            os.makedirs(args.log_dir, exist_ok=True)
            log = open(os.path.join(args.log_dir, f'{node}.log'), 'w')
            logs[node] = log
        procs[node] = start_node(node, *common, *extra, env=env, log=log)
    probe = Probe('bench_live', domain_id=domain)
    pub = probe.publisher('tactile/events', PointCloud2, depth=2000)
    results: dict[str, Any] = {'domain_id': domain, 'n_taxels': n_taxels, 'goals': GOALS,
                               'cpu_count': os.cpu_count(), 'load_avg': os.getloadavg()}
    try:
        ok = probe.wait_for(lambda: (pub.get_subscription_count() >= 2 and
                                     all(n in probe.diagnostics for n in NODES)) or
                            any(p.poll() is not None for p in procs.values()), timeout=90.0)
        ok = ok and all(p.poll() is None for p in procs.values())
        if not ok:
            dead = {n: p.poll() for n, p in procs.items()}
            print(f'bench live: nodes did not come up within 90 s (exit codes {dead})')
            return 1
        stream = _Stream(n_taxels)
        print(f'bench live: domain {domain}, {n_taxels} taxels, loopback Fast DDS, '
              f'{os.cpu_count()} CPUs, load {os.getloadavg()[0]:.2f}')
        # ---- phase 1: latency, grasp-like bursts of 1 ms packets
        per_packet = max(1, int(round(args.latency_rate * 1e-3)))
        burst = max(1, int(round(min(grasp_s + 0.1, args.latency_s) * 1e3)))
        sent = 0
        t_end = time.monotonic() + args.latency_s
        while time.monotonic() < t_end:
            _send_paced(pub, lambda: stream.packet(per_packet, 1_000_000), burst, 1e-3)
            sent += burst
            stream.gap(0.35)
            time.sleep(0.35)
        probe.wait_for(lambda: all(int(probe.diagnostics[n].get('packets_processed', 0))
                                   >= sent for n in NODES), timeout=10.0)
        time.sleep(0.6)
        lat = {}
        for n in NODES:
            d = probe.diag(n)
            lat[n] = {'p50_ms': float(d['decision_latency_p50_ms']),
                      'p99_ms': float(d['decision_latency_p99_ms']),
                      'decisions': int(d['decisions']), 'model': d['model']}
            print(f'  {n:14s} decision latency p50 {lat[n]["p50_ms"]:.3f} ms, p99 '
                  f'{lat[n]["p99_ms"]:.3f} ms over {lat[n]["decisions"]} decisions '
                  f'({d["model"]}) at {args.latency_rate:.3g} events/s')
        results['latency'] = lat
        # ---- phase 2: throughput levels
        period_ns = int(args.packet_ms * 1e6)
        n_pk = max(1, int(round(args.level_s * 1e3 / args.packet_ms)))
        levels = []
        best = {n: 0.0 for n in NODES}
        for rate in args.levels:
            per = max(1, int(round(rate * args.packet_ms * 1e-3)))
            stream.gap(0.5)
            before = {n: probe.diag(n) for n in NODES}
            wall = _send_paced(pub, lambda: stream.packet(per, period_ns), n_pk,
                               args.packet_ms * 1e-3)
            sent += n_pk
            t_sent = time.perf_counter()
            caught = {}
            for n in NODES:
                done = probe.wait_for(lambda n=n: int(probe.diagnostics[n].get(
                    'packets_processed', 0)) >= sent, timeout=args.drain_s + 0.3)
                caught[n] = (time.perf_counter() - t_sent) if done else None
            probe.wait_for(lambda: all(int(probe.diagnostics[n].get('packets_received', 0))
                                       >= sent for n in NODES), timeout=5.0)
            time.sleep(0.3)
            row = {'events_per_s': per * 1e3 / args.packet_ms, 'events_per_packet': per,
                   'send_wall_s': wall, 'nodes': {}}
            for n in NODES:
                d = probe.diag(n)
                dropped = int(d['packets_dropped_queue_full']) - \
                    int(before[n]['packets_dropped_queue_full'])
                recv = int(d['packets_received']) - int(before[n]['packets_received'])
                ok = (dropped == 0 and recv == n_pk and caught[n] is not None
                      and caught[n] <= args.drain_s)
                row['nodes'][n] = {'received': recv, 'sent': n_pk, 'dropped': dropped,
                                   'catch_up_s': caught[n], 'sustained': ok}
                if ok:
                    best[n] = max(best[n], row['events_per_s'])
            levels.append(row)
            print(f'  {row["events_per_s"]:10.3g} events/s: ' + '; '.join(
                f'{n} recv {v["received"]}/{v["sent"]} dropped {v["dropped"]} catch-up '
                + ('-' if v['catch_up_s'] is None else f'{v["catch_up_s"]:.2f} s')
                + (' ok' if v['sustained'] else ' NOT sustained')
                for n, v in row['nodes'].items()))
            if not any(v['sustained'] for v in row['nodes'].values()):
                # recover: wait for the queues to drain before stopping
                probe.wait_for(lambda: all(int(probe.diagnostics[n].get('queue_depth', 1))
                                           == 0 for n in NODES), timeout=20.0)
                break
            if wall > args.level_s * 1.5:
                print('  (publisher could not keep pace; stopping the ramp)')
                break
        results['throughput'] = levels
        results['sustained_events_per_s'] = best
        print('summary: ' + '; '.join(
            f'{n}: p50 {lat[n]["p50_ms"]:.2f} ms p99 {lat[n]["p99_ms"]:.2f} ms, '
            f'sustained {best[n]:.3g} events/s' for n in NODES))
        print(f'goals: slip p99 <= {GOALS["slip_p99_ms"]} ms '
              f'({"met" if lat["slip_detector"]["p99_ms"] <= GOALS["slip_p99_ms"] else "MISSED"})'
              f', class p99 <= {GOALS["class_p99_ms"]} ms '
              f'({"met" if lat["classifier"]["p99_ms"] <= GOALS["class_p99_ms"] else "MISSED"})'
              f', >= 1e6 events/s '
              f'({"met" if min(best.values()) >= GOALS["events_per_s"] else "MISSED"})')
        if args.json:
            with open(args.json, 'w') as f:
                json.dump(results, f, indent=2)
        return 0
    finally:
        probe.close()
        for p in procs.values():
            stop_node(p)
        for f in logs.values():
            f.close()
