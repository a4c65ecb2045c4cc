"""``lsn-ros bench live``: the live nodes through real Fast DDS on loopback.

Starts ``classifier`` (auto grasp windows) and ``slip_detector`` as their own processes
(default models unless ``--objects-ckpt`` / ``--slip-ckpt``), on a domain id of our own
with ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``, and publishes synthetic event packets
(PointCloud2, ``msg_adapters`` encoding) at controlled rates:

One node at a time (so the two do not compete for the CPU), ``--runs`` times (default 3),
each run a fresh node process (start-up and thread scheduling vary per process: that is
what a robot team's p99 must survive):

1. **latency**: grasp-like bursts at ``--latency-rate`` events/s (1 ms packets for the slip
   detector, 10 ms for the classifier); the node measures each decision's latency from
   packet receipt (subscription callback) to publish and reports p50 / p99 / p99.9 in
   ``/diagnostics`` (``decision_latency_*``), the engine's share (``compute_latency_*``)
   and, when it has them, per-stage percentiles (``stage.<name>_p50_ms`` / ``_p99_ms`` /
   ``_p999_ms``). Each run's numbers are printed and kept; the overall row is the median
   of the runs' p50 and the worst run's p99 and p99.9 (conservative: percentiles of
   separate runs cannot be pooled from their summaries).
2. **throughput** (last run only): increasing event rates in ``--packet-ms`` packets; a
   level is *sustained* when every packet sent was received and processed, none was
   dropped by the bounded queue or lost before the node, and the node caught up within
   ``--drain-s`` after the level ended.

With ``perception`` in ``--nodes`` (default), **memory**: the ``perception`` process (both
nodes in one process) and then the two node processes, each fed 3 s of 1 ms packets at
``--latency-rate``, report RSS and peak RSS (VmHWM); goal: the pair in one process peaks
at <= 320 MB.

Everything shares the CPU with the publisher (this process): on a 2-core machine with
other jobs the numbers are pessimistic. Goals: slip p99 <= 2 ms and p99.9 <= 5
ms, classifier p99 <= 2 ms, >= 1e7 events/s sustained per node.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import threading
import time
from typing import Any

import numpy as np

GOALS = {'slip_p99_ms': 2.0, 'slip_p999_ms': 5.0, 'class_p99_ms': 2.0, 'events_per_s': 1e7,
         'stall_catch_up_s': 0.5, 'pair_rss_mb': 320.0}
#: packets in the sensor's global frame (taxels 0..L-1): valid whatever finger_frames says
FRAME_ID = 'tactile'


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument('--objects-ckpt', default='', help='classifier checkpoint (default: '
                   'the shipped models/objects.pt)')
    p.add_argument('--slip-ckpt', default='', help='slip checkpoint (default models/slip.pt)')
    p.add_argument('--latency-s', type=float, default=6.0, help='latency phase length (s)')
    p.add_argument('--latency-rate', type=float, default=2e5,
                   help='events/s during the latency phase')
    p.add_argument('--levels', type=float, nargs='+',
                   default=[2.5e5, 1e6, 4e6, 8e6, 1.6e7, 3.2e7],
                   help='event rates (events/s) of the throughput phase')
    p.add_argument('--level-s', type=float, default=2.0, help='seconds per level')
    p.add_argument('--packet-ms', type=float, default=10.0,
                   help='packet period of the throughput phase (ms)')
    p.add_argument('--drain-s', type=float, default=1.0,
                   help='a level is sustained if the node caught up within this long')
    p.add_argument('--nodes', nargs='+', default=['slip_detector', 'classifier', 'perception'],
                   choices=['slip_detector', 'classifier', 'perception'],
                   help='which nodes to measure; perception: memory (RSS) of the one-process '
                   'pair against the two node processes, under the same packets')
    p.add_argument('--runs', type=int, default=3,
                   help='runs per node, each a fresh node process (latency every run, the '
                   'throughput ramp in the last)')
    p.add_argument('--start-timeout-s', type=float, default=120.0,
                   help='give up when a node is not up after this long')
    p.add_argument('--reliable-input', action='store_true',
                   help='start the nodes with input_reliable:=true (default: the nodes\' '
                   'own default, BEST_EFFORT, where large packets can be lost in DDS)')
    p.add_argument('--stall-s', type=float, default=1.0,
                   help='stall case: the node process is stopped (SIGSTOP) this long while '
                   '1 ms packets keep coming, then resumed; the time until it has '
                   'processed every packet sent is reported (0 = skip the stall case)')
    p.add_argument('--stall-rate', type=float, default=1e4,
                   help='events/s of the stall case\'s 1 ms packets (default 1e4, a '
                   'NeuTouch-like sensor touched on many taxels)')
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
        msg = events_msg(ev, self.t_ns, frame_id=FRAME_ID)
        self.t_ns += period_ns
        return msg

    def gap(self, seconds: float) -> None:
        self.t_ns += int(seconds * 1e9)


def _n_taxels(path: str, task: str) -> int:
    from lsn_ros import serving
    from lsn_ros.checkpoint import read_raw
    raw = read_raw(serving.resolve_checkpoint(path, task))
    return int(raw['model']['kwargs']['n_locations'])


def _window_s(path: str) -> float:
    from lsn_ros import serving
    from lsn_ros.checkpoint import read_raw
    raw = read_raw(serving.resolve_checkpoint(path, 'objects'))
    kw, b = raw['model']['kwargs'], raw['binning']
    return kw['n_steps'] * b['bin_duration_s']


def _send_paced(pub: Any, msgs_fn: Any, n: int, period_s: float,
                prebuild: bool = False) -> float:
    """Publish ``n`` packets from ``msgs_fn()`` every ``period_s``; return wall time.

    ``prebuild``: build and serialize every packet first, so the paced loop only
    publishes (the latency phase: the publisher must not compete with the node)."""
    from lsn_ros.nodes.probe import serialized
    ready = [serialized(msgs_fn()) for _ in range(n)] if prebuild else None
    t0 = time.perf_counter()
    for i in range(n):
        msg = ready[i] if ready is not None else msgs_fn()
        due = t0 + i * period_s
        d = due - time.perf_counter()
        if d > 0:
            time.sleep(d)
        pub.publish(msg)
    return time.perf_counter() - t0


def _f(d: dict[str, str], key: str) -> float | None:
    """A float diagnostics value, None when absent or not a number (keys of other
    versions of the nodes must not break the bench)."""
    try:
        v = float(d[key])
    except (KeyError, TypeError, ValueError):
        return None
    return None if v != v else v  # NaN: no samples yet


#: the nodes' stages in the order a packet passes them (others follow by name)
STAGE_ORDER = ('dds', 'executor', 'queue', 'decode', 'guard', 'engine', 'publish')


def _stage_key(name: str) -> tuple[int, str]:
    return (STAGE_ORDER.index(name) if name in STAGE_ORDER else len(STAGE_ORDER), name)


def stages(d: dict[str, str]) -> dict[str, dict[str, float]]:
    """``stage.<name>_p50_ms`` / ``_p99_ms`` / ``_p999_ms`` keys -> ``{name: {p50: ..}}``."""
    out: dict[str, dict[str, float]] = {}
    for k in d:
        if not k.startswith('stage.') or not k.endswith('_ms'):
            continue
        name, _, q = k[len('stage.'):-len('_ms')].rpartition('_')
        v = _f(d, k)
        if name and q in ('p50', 'p99', 'p999') and v is not None:
            out.setdefault(name, {})[q] = v
    return out


def _lost(d: dict[str, str]) -> int:
    return int(_f(d, 'packets_lost_before_node') or 0)


def _node_args(node: str, ckpt: str, args: argparse.Namespace) -> list[str]:
    """The ROS arguments of a latency / throughput run's node: 4 Hz diagnostics, input
    and queue depth 5000, its checkpoint when given, ``input_reliable`` with
    ``--reliable-input``, auto grasp windows (0.2 s idle) for the classifier."""
    extra = ['-p', 'diagnostics_period_s:=0.25', '-p', 'input_depth:=5000',
             '-p', 'max_queue_packets:=5000']
    if ckpt:
        extra += ['-p', f'checkpoint:={ckpt}']
    if args.reliable_input:
        extra += ['-p', 'input_reliable:=true']
    if node == 'classifier':
        extra += ['-p', 'grasp_mode:=auto', '-p', 'auto_idle_s:=0.2']
    return extra


def _open_log(log_dir: str, name: str) -> Any:
    """A new log file ``<log_dir>/<name>.log`` (the folder made if needed), or
    ``subprocess.DEVNULL`` when ``log_dir`` is empty."""
    if not log_dir:
        return subprocess.DEVNULL
    os.makedirs(log_dir, exist_ok=True)
    return open(os.path.join(log_dir, f'{name}.log'), 'w')


def _processed(probe: Any, node: str) -> int:
    """``packets_processed`` of ``node``'s latest diagnostics (0 when absent)."""
    return int(_f(probe.diagnostics[node], 'packets_processed') or 0)


def _latency_phase(node: str, probe: Any, pub: Any, stream: _Stream,
                   args: argparse.Namespace, grasp_s: float, tag: str
                   ) -> tuple[dict[str, Any], int]:
    """The latency phase on a node that is up: a 0.5 s warm-up, a ``reset`` of the
    node's statistics, then grasp-like bursts (``grasp_s`` + 0.1 s, at most
    ``--latency-s``, of 1 ms packets for the slip detector and 10 ms packets for the
    classifier at ``--latency-rate`` events/s, 0.35 s apart) for ``--latency-s``.
    Returns the node's latency figures (printed too) and the packets it was sent in all
    (its ``packets_processed`` count to wait for)."""
    from std_srvs.srv import Trigger
    period_ms = 1.0 if node == 'slip_detector' else 10.0
    per_packet = max(1, int(round(args.latency_rate * period_ms * 1e-3)))
    burst = max(1, int(round(min(grasp_s + 0.1, args.latency_s) * 1e3 / period_ms)))
    # warm-up burst (first calls, discovery, caches), then restart the node's stats
    _send_paced(pub, lambda: stream.packet(per_packet, int(period_ms * 1e6)),
                int(500 / period_ms), period_ms * 1e-3)
    stream.gap(0.5)
    time.sleep(0.5)
    probe.call(Trigger, f'/{node}/reset', Trigger.Request())
    time.sleep(1.0)  # > two diagnostics periods: the counters below are current
    sent = _processed(probe, node)
    t_end = time.monotonic() + args.latency_s
    while time.monotonic() < t_end:
        _send_paced(pub, lambda: stream.packet(per_packet, int(period_ms * 1e6)), burst,
                    period_ms * 1e-3, prebuild=True)
        sent += burst
        stream.gap(0.35)
        time.sleep(0.35)
    if not probe.wait_for(lambda: _processed(probe, node) >= sent, timeout=60.0):
        print(f'  {tag}: only {_processed(probe, node)} of {sent} packets processed after '
              '60 s', flush=True)
    time.sleep(0.6)
    d = probe.diag(node)
    lat = {'p50_ms': _f(d, 'decision_latency_p50_ms'),
           'p99_ms': _f(d, 'decision_latency_p99_ms'),
           'p999_ms': _f(d, 'decision_latency_p999_ms'),
           'compute_p50_ms': _f(d, 'compute_latency_p50_ms'),
           'compute_p99_ms': _f(d, 'compute_latency_p99_ms'),
           'decisions': int(_f(d, 'decisions') or 0), 'model': d.get('model', '?'),
           'stages': stages(d), 'events_per_s': args.latency_rate,
           'packet_ms': period_ms}
    _print_latency(tag, lat)
    return lat, sent


def _print_latency(tag: str, lat: dict[str, Any]) -> None:
    """One run's latency line and its per-stage lines, in :data:`STAGE_ORDER`."""
    print(f'  {tag}: decision latency p50 {_ms(lat["p50_ms"])}, p99 '
          f'{_ms(lat["p99_ms"])}, p99.9 {_ms(lat["p999_ms"])} (engine share p50 '
          f'{_ms(lat["compute_p50_ms"])} / p99 {_ms(lat["compute_p99_ms"])}) over '
          f'{lat["decisions"]} decisions ({lat["model"]}; {lat["events_per_s"]:.3g} '
          f'events/s in {lat["packet_ms"]:g} ms packets)', flush=True)
    for name, q in sorted(lat['stages'].items(), key=lambda kv: _stage_key(kv[0])):
        print(f'  {"":14s}   stage {name:18s} p50 {_ms(q.get("p50"))}  p99 '
              f'{_ms(q.get("p99"))}  p99.9 {_ms(q.get("p999"))}', flush=True)


def _throughput_level(node: str, probe: Any, pub: Any, stream: _Stream,
                      args: argparse.Namespace, rate: float, sent: int, tag: str
                      ) -> tuple[dict[str, Any], int]:
    """One throughput level: ``--level-s`` of ``--packet-ms`` packets at ``rate``
    events/s after a 0.5 s gap, ``sent`` packets having been sent before. Returns the
    level's row (printed too; ``sustained``: every packet received, none dropped or
    lost, caught up within ``--drain-s``) and the new total of packets sent."""
    period_ns = int(args.packet_ms * 1e6)
    n_pk = max(1, int(round(args.level_s * 1e3 / args.packet_ms)))
    per = max(1, int(round(rate * args.packet_ms * 1e-3)))
    stream.gap(0.5)
    before = probe.diag(node)
    wall = _send_paced(pub, lambda: stream.packet(per, period_ns), n_pk,
                       args.packet_ms * 1e-3)
    sent += n_pk
    t_sent = time.perf_counter()
    done = probe.wait_for(lambda: _processed(probe, node) >= sent, timeout=args.drain_s + 0.3)
    catch_up = (time.perf_counter() - t_sent) if done else None
    probe.wait_for(lambda: int(_f(probe.diagnostics[node], 'packets_received') or 0)
                   >= sent, timeout=5.0)
    time.sleep(0.3)
    d = probe.diag(node)
    dropped = int(_f(d, 'packets_dropped_queue_full') or 0) - \
        int(_f(before, 'packets_dropped_queue_full') or 0)
    recv = int(_f(d, 'packets_received') or 0) - int(_f(before, 'packets_received') or 0)
    lost = _lost(d) - _lost(before)
    ok = (dropped == 0 and lost <= 0 and recv == n_pk and catch_up is not None
          and catch_up <= args.drain_s)
    row = {'events_per_s': per * 1e3 / args.packet_ms, 'events_per_packet': per,
           'sent': n_pk, 'received': recv, 'dropped': dropped,
           'lost_before_node': lost, 'catch_up_s': catch_up, 'send_wall_s': wall,
           'sustained': ok}
    print(f'  {tag}: {row["events_per_s"]:10.3g} events/s: recv {recv}/{n_pk} '
          f'dropped {dropped} lost before node {lost} caught up ' +
          ('-' if catch_up is None else f'{catch_up:.2f} s') +
          (' ok' if ok else ' NOT sustained'), flush=True)
    return row, sent


def _throughput_phase(node: str, probe: Any, pub: Any, stream: _Stream,
                      args: argparse.Namespace, sent: int, tag: str
                      ) -> tuple[list[dict[str, Any]], float]:
    """The ``--levels`` in order (:func:`_throughput_level`) until one is not sustained
    (then waiting up to 30 s for the node's queue to empty) or the publisher took over
    1.5 x ``--level-s`` for one. Returns the levels' rows and the highest sustained rate
    (events/s; 0.0 when none)."""
    levels, best = [], 0.0
    for rate in args.levels:
        row, sent = _throughput_level(node, probe, pub, stream, args, rate, sent, tag)
        levels.append(row)
        if row['sustained']:
            best = max(best, row['events_per_s'])
        else:
            probe.wait_for(lambda: int(_f(probe.diagnostics[node], 'queue_depth') or 0)
                           == 0, timeout=30.0)
            break
        if row['send_wall_s'] > args.level_s * 1.5:
            print('  (the publisher could not keep pace; stopping the ramp)')
            break
    return levels, best


def _bench_node(node: str, ckpt: str, args: argparse.Namespace, env: dict[str, str],
                domain: int, n_taxels: int, grasp_s: float, run_i: int, ramp: bool
                ) -> dict[str, Any]:
    """Start one node, measure its latency (and, with ``ramp``, its sustained rate),
    stop it."""
    from sensor_msgs.msg import PointCloud2

    from lsn_ros.nodes.probe import Probe, start_node, stop_node
    extra = _node_args(node, ckpt, args)
    log = _open_log(args.log_dir, f'{node}_run{run_i + 1}')
    proc = start_node(node, *extra, env=env, log=log)
    probe = Probe(f'bench_live_{node}', domain_id=domain)
    topic = 'tactile/events'
    pub = probe.publisher(topic, PointCloud2, depth=5000)
    out: dict[str, Any] = {'node': node, 'run': run_i + 1}
    tag = f'{node:14s} run {run_i + 1}'
    try:
        ok = probe.wait_for(lambda: (pub.get_subscription_count() >= 1 and
                                     node in probe.diagnostics) or proc.poll() is not None,
                            timeout=args.start_timeout_s)
        if not ok or proc.poll() is not None:
            raise RuntimeError(f'{node} did not come up within {args.start_timeout_s:g} s '
                               f'(exit code {proc.poll()}; --log-dir keeps its log)')
        stream = _Stream(n_taxels, seed=run_i)
        out['latency'], sent = _latency_phase(node, probe, pub, stream, args, grasp_s, tag)
        if not ramp:
            return out
        levels, best = _throughput_phase(node, probe, pub, stream, args, sent, tag)
        out['throughput'] = levels
        out['sustained_events_per_s'] = best
        return out
    finally:
        probe.close()
        stop_node(proc)
        if log is not subprocess.DEVNULL:
            log.close()


def _stall_case(node: str, ckpt: str, args: argparse.Namespace, env: dict[str, str],
                domain: int, n_taxels: int) -> dict[str, Any]:
    """A fresh node fed 1 ms packets at ``--stall-rate``; its process is stopped for
    ``--stall-s`` (a busy robot computer: no thread of it runs) while the packets keep
    coming, then resumed with the feed going on. Returns the catch-up time (resume ->
    every packet sent until the resume processed or counted lost before the node, seen in
    20 Hz /diagnostics: a lost packet is reported, not waited for) and the packets lost
    before the node or dropped by its queue."""
    from sensor_msgs.msg import PointCloud2

    from lsn_ros.nodes.probe import Probe, start_node, stop_node
    extra = ['-p', 'diagnostics_period_s:=0.05'] + (['-p', f'checkpoint:={ckpt}']
                                                    if ckpt else [])
    if node == 'classifier':
        extra += ['-p', 'grasp_mode:=auto', '-p', 'auto_idle_s:=5.0']
    proc = start_node(node, *extra, env=env, log=subprocess.DEVNULL)
    probe = Probe(f'bench_stall_{node}', domain_id=domain)
    pub = probe.publisher('tactile/events', PointCloud2, depth=5000)
    try:
        if not probe.wait_for(lambda: (pub.get_subscription_count() >= 1 and
                                       node in probe.diagnostics) or
                              proc.poll() is not None, timeout=args.start_timeout_s) \
                or proc.poll() is not None:
            raise RuntimeError(f'{node} did not come up for the stall case')
        return _measure_stall(node, proc, probe, pub, args, n_taxels)
    finally:
        probe.close()
        stop_node(proc)


def _measure_stall(node: str, proc: subprocess.Popen, probe: Any, pub: Any,
                   args: argparse.Namespace, n_taxels: int) -> dict[str, Any]:
    """The stall case on a node that is up (see :func:`_stall_case`)."""
    import signal
    stream = _Stream(n_taxels, seed=7)
    per = max(1, int(round(args.stall_rate * 1e-3)))

    def diag_int(key: str) -> int:
        return int(_f(probe.diagnostics[node], key) or 0)

    def send(seconds: float) -> int:
        n = int(round(seconds * 1e3))
        _send_paced(pub, lambda: stream.packet(per, 1_000_000), n, 1e-3)
        return n
    sent = send(1.0)
    probe.wait_for(lambda: diag_int('packets_processed') >= sent, timeout=30.0)
    before = dict(probe.diagnostics[node])
    proc.send_signal(signal.SIGSTOP)
    try:
        sent += send(args.stall_s)
    finally:
        proc.send_signal(signal.SIGCONT)
    t_cont, due, lost0 = time.perf_counter(), sent, _lost(before)
    caught: list[float] = []

    def current() -> bool:   # every packet sent before the resume processed, or lost
        return diag_int('packets_processed') + _lost(probe.diagnostics[node]) - lost0 >= due

    def watch() -> None:   # while the feed goes on
        if probe.wait_for(current, 10.0, 0.005):
            caught.append(time.perf_counter() - t_cont)
    watcher = threading.Thread(target=watch, daemon=True)
    watcher.start()
    sent += send(1.0)
    watcher.join()
    probe.wait_for(lambda: diag_int('packets_processed') >= sent, timeout=10.0)
    time.sleep(0.2)
    d = probe.diag(node)
    res = {'stall_s': args.stall_s, 'events_per_s': per * 1e3, 'packet_ms': 1.0,
           'sent': sent, 'catch_up_s': caught[0] if caught else None,
           'lost_before_node': _lost(d) - _lost(before),
           'dropped': int(_f(d, 'packets_dropped_queue_full') or 0) -
           int(_f(before, 'packets_dropped_queue_full') or 0),
           'processed': int(_f(d, 'packets_processed') or 0)}
    c = res['catch_up_s']
    print(f'  {node:14s} stall {args.stall_s:g} s at {per * 1e3:.3g} events/s: caught '
          f'up {"-" if c is None else f"{c:.2f} s"} after the resume; lost before '
          f'node {res["lost_before_node"]}, dropped {res["dropped"]}, processed '
          f'{res["processed"]}/{sent}', flush=True)
    return res


def _ms(v: float | None) -> str:
    return '-' if v is None else f'{v:.3f} ms'


def overall(runs: list[dict[str, Any]]) -> dict[str, Any]:
    """Across runs: median of the p50s, worst p99 and p99.9 (also per stage)."""
    lats = [r['latency'] for r in runs if 'latency' in r]

    def col(key: str, stats: list[dict[str, Any]] = lats) -> list[float]:
        return [x[key] for x in stats if x.get(key) is not None]
    out: dict[str, Any] = {
        'runs': len(lats),
        'p50_ms': float(np.median(col('p50_ms'))) if col('p50_ms') else None,
        'p99_ms': max(col('p99_ms'), default=None),
        'p999_ms': max(col('p999_ms'), default=None),
        'compute_p50_ms': float(np.median(col('compute_p50_ms'))) if col('compute_p50_ms')
        else None,
        'compute_p99_ms': max(col('compute_p99_ms'), default=None),
        'decisions': sum(x['decisions'] for x in lats)}
    names = sorted({n for x in lats for n in x.get('stages', {})})
    st = {}
    for n in names:
        qs = [x['stages'][n] for x in lats if n in x.get('stages', {})]

        def vals(q: str) -> list[float]:
            return [v[q] for v in qs if v.get(q) is not None]
        st[n] = {'p50': float(np.median(vals('p50'))) if vals('p50') else None,
                 'p99': max(vals('p99'), default=None),
                 'p999': max(vals('p999'), default=None)}
    out['stages'] = st
    return out


def _measure_nodes(args: argparse.Namespace, env: dict[str, str], domain: int,
                   n_taxels: int, grasp_s: float, results: dict[str, Any]) -> None:
    """Every node of ``--nodes`` in turn: ``--runs`` fresh runs (the throughput ramp in
    the last), then the stall case (``--stall-s`` > 0), and with ``perception`` the
    memory comparison; each node's results go in ``results[node]``.

    Raises:
        RuntimeError: a node did not come up or did not process its packets.
    """
    for node, ck in (('slip_detector', args.slip_ckpt), ('classifier', args.objects_ckpt)):
        if node not in args.nodes:
            continue
        runs = [_bench_node(node, ck, args, env, domain, n_taxels, grasp_s, i,
                            ramp=i == args.runs - 1) for i in range(args.runs)]
        last = runs[-1]
        results[node] = {'runs': runs, 'overall': overall(runs),
                         'throughput': last.get('throughput', []),
                         'sustained_events_per_s': last.get('sustained_events_per_s', 0.0),
                         # kept for readers of the one-run JSON
                         'latency': {**overall(runs), 'model': last['latency']['model']}}
        if args.stall_s > 0:
            results[node]['stall'] = _stall_case(node, ck, args, env, domain, n_taxels)
    if 'perception' in args.nodes:
        results['perception'] = _bench_rss(args, env, domain, n_taxels)


def _print_summary(n_runs: int, measured: list[tuple[str, dict[str, Any]]]) -> None:
    """The summary table over the runs: each measured node's overall percentiles,
    sustained rate and per-stage percentiles (or why there are none)."""
    print(f'summary over {n_runs} run(s) (p50: median of runs; p99, p99.9: worst run):')
    for n, r in measured:
        o = r['overall']
        print(f'  {n:14s} p50 {_ms(o["p50_ms"])}  p99 {_ms(o["p99_ms"])}  p99.9 '
              f'{_ms(o["p999_ms"])}  engine share p50 {_ms(o["compute_p50_ms"])} / p99 '
              f'{_ms(o["compute_p99_ms"])}; sustained {r["sustained_events_per_s"]:.3g} '
              'events/s')
        for name, q in sorted(o['stages'].items(), key=lambda kv: _stage_key(kv[0])):
            print(f'  {"":14s} stage {name:18s} p50 {_ms(q["p50"])}  p99 {_ms(q["p99"])}  '
                  f'p99.9 {_ms(q["p999"])}')
        if not o['stages']:
            print(f'  {"":14s} (no stage.* keys in its /diagnostics: no stage breakdown)')


def _verdict(v: float | None, goal: float) -> str:
    """``'met'`` when ``v <= goal``, ``'MISSED'`` above it, ``'not measured'`` for None."""
    return 'not measured' if v is None else ('met' if v <= goal else 'MISSED')


def _node_goals(n: str, r: dict[str, Any]) -> list[str]:
    """The goal verdicts of one measured node: its latency percentiles against
    :data:`GOALS`, its sustained rate and, when run, its stall case."""
    o = r['overall']
    if n == 'slip_detector':
        goals = [f'slip p99 <= {GOALS["slip_p99_ms"]} ms '
                 f'({_verdict(o["p99_ms"], GOALS["slip_p99_ms"])})',
                 f'slip p99.9 <= {GOALS["slip_p999_ms"]} ms '
                 f'({_verdict(o["p999_ms"], GOALS["slip_p999_ms"])})']
    else:
        goals = [f'classifier p99 <= {GOALS["class_p99_ms"]} ms '
                 f'({_verdict(o["p99_ms"], GOALS["class_p99_ms"])})']
    ok = r['sustained_events_per_s'] >= GOALS['events_per_s']
    goals.append(f'{n} >= {GOALS["events_per_s"]:.0e} events/s '
                 f'({"met" if ok else "MISSED"})')
    st = r.get('stall')
    if st:
        c = st['catch_up_s']
        good = c is not None and c <= GOALS['stall_catch_up_s'] and \
            st['lost_before_node'] <= 0 and st['dropped'] == 0
        goals.append(f'{n} catches up a {st["stall_s"]:g} s stall within '
                     f'{GOALS["stall_catch_up_s"]} s, nothing lost '
                     f'({"met" if good else "MISSED"})')
    return goals


def run(args: argparse.Namespace) -> int:
    from lsn_ros import rosenv

    if args.runs < 1:
        print('bench live: --runs must be >= 1')
        return 2
    domain = rosenv.isolate_this_process()
    env = rosenv.loopback_env(domain)
    n_taxels = _n_taxels(args.objects_ckpt, 'objects')
    if _n_taxels(args.slip_ckpt, 'slip') != n_taxels:
        print('bench live: the two checkpoints serve different sensors; give matching ones')
        return 2
    grasp_s = _window_s(args.objects_ckpt)
    load = os.getloadavg()
    print(f'bench live: domain {domain}, {n_taxels} taxels, loopback Fast DDS, '
          f'{os.cpu_count()} CPUs, load average {load[0]:.2f} (other jobs share the CPU); '
          f'one node at a time, {args.runs} run(s) each, publisher in this process',
          flush=True)
    results: dict[str, Any] = {'domain_id': domain, 'n_taxels': n_taxels, 'goals': GOALS,
                               'cpu_count': os.cpu_count(), 'load_avg_start': load,
                               'runs': args.runs}
    try:
        _measure_nodes(args, env, domain, n_taxels, grasp_s, results)
    except RuntimeError as exc:
        print(f'bench live: {exc}')
        return 1
    results['load_avg_end'] = os.getloadavg()
    measured = [(n, results[n]) for n in ('slip_detector', 'classifier') if n in results]
    _print_summary(args.runs, measured)
    goals = [g for n, r in measured for g in _node_goals(n, r)]
    if 'perception' in results:
        peak = results['perception']['perception']['peak_mb']
        goals.append(f'perception (both nodes) peak RSS <= {GOALS["pair_rss_mb"]} MB '
                     f'({"met" if peak <= GOALS["pair_rss_mb"] else "MISSED"})')
    print('goals: ' + ', '.join(goals) +
          f'; load average at the end {results["load_avg_end"][0]:.2f}')
    if args.json:
        with open(args.json, 'w') as f:
            json.dump(results, f, indent=2)
    return 0


# --------------------------------------------------------------------------- memory
def _memory_mb(pid: int) -> dict[str, float]:
    """``rss_mb`` (VmRSS) and ``peak_mb`` (VmHWM) of a process."""
    kb = {}
    with open(f'/proc/{pid}/status') as f:
        for line in f:
            if line.startswith(('VmRSS:', 'VmHWM:')):
                kb[line.split(':')[0]] = int(line.split()[1])
    return {'rss_mb': kb['VmRSS'] / 1024, 'peak_mb': kb['VmHWM'] / 1024}


def _bench_rss(args: argparse.Namespace, env: dict[str, str], domain: int,
               n_taxels: int, seconds: float = 3.0) -> dict[str, Any]:
    """Memory of the pair: the ``perception`` process (both nodes), then ``classifier``
    and ``slip_detector`` processes one at a time, each fed ``seconds`` of 1 ms packets
    at ``--latency-rate`` events/s on ``tactile/events`` and measured once it has
    processed them. Returns per executable ``rss_mb`` / ``peak_mb`` and the separate
    processes' sums.

    Raises:
        RuntimeError: a process did not come up or did not process the packets.
    """
    from sensor_msgs.msg import PointCloud2

    from lsn_ros.nodes.probe import Probe, start_node, stop_node
    cks = {'classifier': args.objects_ckpt, 'slip_detector': args.slip_ckpt}
    out: dict[str, Any] = {}
    for exe, names in (('perception', ('classifier', 'slip_detector')),
                       ('classifier', ('classifier',)), ('slip_detector', ('slip_detector',))):
        extra = ['-p', 'diagnostics_period_s:=0.25']
        extra += [a for n in names if cks[n] for a in ('-p', f'{n}:checkpoint:={cks[n]}')]
        proc = start_node(exe, *extra, env=env)
        probe = Probe(f'bench_rss_{exe}', domain_id=domain)
        try:
            pub = probe.publisher('tactile/events', PointCloud2, depth=5000)
            if not probe.wait_for(lambda: pub.get_subscription_count() >= len(names) and
                                  all(n in probe.diagnostics for n in names),
                                  args.start_timeout_s) or proc.poll() is not None:
                raise RuntimeError(f'{exe} did not come up (exit code {proc.poll()})')
            stream, n_pk = _Stream(n_taxels), int(seconds * 1e3)
            per = max(1, int(round(args.latency_rate * 1e-3)))
            _send_paced(pub, lambda: stream.packet(per, 1_000_000), n_pk, 1e-3)

            def seen(n: str) -> int:   # taken, or lost before the node (counted)
                return int(_f(probe.diagnostics[n], 'packets_received') or 0) + _lost(
                    probe.diagnostics[n])
            if not probe.wait_for(lambda: all(seen(n) >= n_pk for n in names), 60.0):
                raise RuntimeError(f'{exe} saw only {[seen(n) for n in names]} of the '
                                   f'{n_pk} packets within 60 s')
            time.sleep(1.0)   # the queued ones decided, the counters published
            out[exe] = {**_memory_mb(proc.pid),
                        'lost_before_node': {n: _lost(probe.diag(n)) for n in names},
                        'dropped_queue_full': {n: int(_f(probe.diag(n),
                                                         'packets_dropped_queue_full') or 0)
                                               for n in names}}
        finally:
            probe.close()
            stop_node(proc)
        print(f'  memory {exe:14s} RSS {out[exe]["rss_mb"]:.0f} MB, peak '
              f'{out[exe]["peak_mb"]:.0f} MB ({" + ".join(names)}; of {n_pk} packets lost '
              f'before the node {out[exe]["lost_before_node"]}, dropped by the full queue '
              f'{out[exe]["dropped_queue_full"]})', flush=True)
    for key in ('rss_mb', 'peak_mb'):
        out[f'separate_{key}'] = out['classifier'][key] + out['slip_detector'][key]
    print(f'  memory of the pair: one process {out["perception"]["peak_mb"]:.0f} MB peak, '
          f'two processes {out["separate_peak_mb"]:.0f} MB peak', flush=True)
    return out
