"""``lsn-ros demo`` (README command 1): the live graph on synthetic bags.

1. writes small synthetic bags (``lsn_ros.data.synth``: objects and slip, sample seed
   ``--seed``, which the default models never saw) into a cache folder;
2. starts ``classifier`` (grasp windows from the replayed ``grasp_active``),
   ``slip_detector`` and one ``replay`` per bag as separate processes, on a ROS domain id
   of its own (``lsn_ros.rosenv``) with ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``;
3. prints, as it happens, each grasp's true and predicted class and each slip alarm with
   its latency, then one summary line (accuracy, alarm latency p50/p99) and, per node, the
   packets it received out of the packets in its bag (from the node's own ``/diagnostics``
   ``packets_received``); a node that did not get every packet fails the demo (exit 1).

Slip alarm latency is measured from the TRUE slip onset: the slip bag's episodes carry a
``slip`` label at the onset (``lsn_ros.data.synth``), replayed at 1x, so the label's
arrival is the onset in stream time; each label (``stable`` hold, ``slip`` or a stable
disturbance) opens a window judged on its own (README "Bags").
"""
from __future__ import annotations

import argparse
import os
from pathlib import Path
import shutil
import tempfile
import threading
import time
from typing import Any

import numpy as np

NS = 'demo'


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument('--grasps-per-class', type=int, default=1,
                        help='object grasps per class (10 classes; default 1)')
    parser.add_argument('--slips-per-class', type=int, default=5,
                        help='slip episodes per class (slip / stable; default 5)')
    parser.add_argument('--rate', type=float, default=1.5,
                        help='replay speed of the objects bag (the slip bag plays at 1x)')
    parser.add_argument('--seed', type=int, default=7, help='sample seed of the bags')
    parser.add_argument('--cache', default=None,
                        help='folder for the bags (default: ~/.cache/lsn_ros/demo)')
    parser.add_argument('--no-cache', action='store_true', help='write the bags to a temp dir')
    parser.add_argument('--objects-ckpt', default='', help='classifier checkpoint '
                        '(default: the shipped models/objects.pt)')
    parser.add_argument('--slip-ckpt', default='', help='slip checkpoint (default: '
                        'models/slip.pt)')
    parser.add_argument('--timeout', type=float, default=115.0,
                        help='give up after this many seconds')
    parser.add_argument('--log-dir', default=None, help='keep the node logs here')


def _cache_dir(args: argparse.Namespace) -> Path:
    if args.cache:
        return Path(args.cache)
    base = os.environ.get('XDG_CACHE_HOME') or os.path.join(os.path.expanduser('~'), '.cache')
    return Path(base) / 'lsn_ros' / 'demo'


def make_bags(folder: Path, *, seed: int, grasps_per_class: int,
              slips_per_class: int) -> tuple[Path, Path]:
    """The demo's synthetic bags (reused when already there: same seed, same bag)."""
    from lsn_ros.data import synth
    folder.mkdir(parents=True, exist_ok=True)
    out = []
    for task, n in (('objects', grasps_per_class), ('slip', slips_per_class)):
        name = f'{task}{"_episodes" if task == "slip" else ""}_seed{seed}_n{n}'
        path = folder / name
        if not (path / 'metadata.yaml').is_file():
            if path.exists():
                shutil.rmtree(path)
            tmp = f'{name}.tmp{os.getpid()}'
            synth.make(task, folder, seed=seed, per_class=n, name=tmp)
            os.replace(folder / tmp, path)
        out.append(path)
    return out[0], out[1]


class _Monitor:
    """Matches the graph's outputs to the replayed truth and prints as it happens."""

    def __init__(self, rate: float, bin_s: float, slip_window_s: float, n_grasps: int):
        self.lock = threading.Lock()
        self.rate = rate
        self.bin_s = bin_s
        self.slip_window_s = slip_window_s
        self.n_grasps = n_grasps
        self.truth: list[str] = []
        self.preds: list[str] = []
        self.running: list[tuple[float, str]] = []   # running decisions of the grasp
        self.t_label = 0.0
        self.slip_windows: list[dict[str, Any]] = []
        self.alarm = False
        self.latencies_ms: list[float] = []

    # objects
    def on_label(self, t: float, msg: Any) -> None:
        with self.lock:
            self.truth.append(msg.data)
            self.running = []
            self.t_label = t

    def on_running(self, t: float, msg: Any) -> None:
        with self.lock:
            self.running.append((t, msg.data))

    def on_final(self, t: float, msg: Any) -> None:
        with self.lock:
            i = len(self.preds)
            self.preds.append(msg.data)
            true = self.truth[i] if i < len(self.truth) else '?'
            ok = msg.data == true
            # the running decision from which the answer stayed right (stream time)
            run = [(tr, lab) for tr, lab in self.running if tr >= self.t_label]
            k = len(run)
            while k > 0 and run[k - 1][1] == true:
                k -= 1
            early = ''
            if ok and k < len(run):
                early = (f'  (right from {(run[k][0] - self.t_label) * self.rate:.2f} s '
                         'into the grasp)')
            self.running = []
            print(f'grasp {i + 1:2d}/{self.n_grasps}: true {true:8s} predicted '
                  f'{msg.data:8s} {"ok" if ok else "WRONG"}{early}', flush=True)

    # slip
    def on_slip_label(self, t: float, msg: Any) -> None:
        with self.lock:
            self._close_window()
            self.slip_windows.append({'label': msg.data, 't0': t, 'alarm_at': None,
                                      'reported': False})

    def _close_window(self) -> None:
        if not self.slip_windows or self.slip_windows[-1]['reported']:
            return
        w = self.slip_windows[-1]
        w['reported'] = True
        i = len(self.slip_windows)
        slip = w['label'] != 'stable'
        if w['alarm_at'] is None:
            verdict = 'missed' if slip else 'ok, no alarm'
        else:
            verdict = 'ok' if slip else 'FALSE ALARM'
        print(f'slip window {i:2d}: true {w["label"]:7s} -> {verdict}', flush=True)

    def on_alarm(self, t: float, msg: Any) -> None:
        with self.lock:
            rising = bool(msg.data) and not self.alarm
            self.alarm = bool(msg.data)
            if not rising or not self.slip_windows:
                return
            w = self.slip_windows[-1]
            if w['alarm_at'] is not None:
                return
            w['alarm_at'] = t
            # slip bag plays at 1x: wall = stream time; a slip window starts at the onset
            lat_ms = (t - w['t0']) * 1e3
            if w['label'] != 'stable':
                self.latencies_ms.append(lat_ms)
                when = f'{lat_ms:.0f} ms after the true slip onset'
            else:
                when = f'{lat_ms:.0f} ms into a stable window'
            print(f'slip alarm ON in window {len(self.slip_windows)} (true '
                  f'{w["label"]}): {when}', flush=True)

    def finish(self) -> None:
        with self.lock:
            self._close_window()

    def summary(self) -> tuple[str, bool]:
        with self.lock:
            n = min(len(self.truth), len(self.preds))
            correct = sum(a == b for a, b in zip(self.truth, self.preds))
            wins = self.slip_windows
            slips = [w for w in wins if w['label'] != 'stable']
            stables = [w for w in wins if w['label'] == 'stable']
            hit = sum(w['alarm_at'] is not None for w in slips)
            false = sum(w['alarm_at'] is not None for w in stables)
            lat = np.array(self.latencies_ms)
            lat_txt = (f'onset -> alarm latency p50 {np.percentile(lat, 50):.0f} ms'
                       f' p99 {np.percentile(lat, 99):.0f} ms' if lat.size else
                       'no alarm latency (no slip detected)')
            acc = correct / max(len(self.truth), 1)
            text = (f'summary: object accuracy {correct}/{len(self.truth)} = '
                    f'{acc * 100:.0f} % ({n} decided); slip {hit}/{len(slips)} detected, '
                    f'{false}/{len(stables)} false alarms; {lat_txt}')
            complete = n == len(self.truth) == self.n_grasps and len(wins) > 0
            return text, complete


def count_packets(bag: Path) -> int:
    """Event packets in ``bag`` (what replay publishes on ``tactile/events``)."""
    from lsn_ros.data import bags
    return sum(1 for _ in bags.iter_raw_messages(bag, [bags.EVENT_TOPIC]))


def delivery_report(probe: Any, expected: dict[str, int], timeout: float = 5.0
                    ) -> tuple[list[str], bool]:
    """Per node: packets received (its ``/diagnostics`` ``packets_received``) of the
    ``expected`` packets of its bag, with every loss counter the node reports.

    Waits up to ``timeout`` for the nodes' next diagnostics (they publish every
    ``diagnostics_period_s``). Returns the lines to print and whether every node got
    every packet (``packets_received`` is the truth; loss counters are printed when not
    zero, and flagged when they contradict a complete delivery).
    """
    def received(node: str) -> int:
        return int(probe.diagnostics.get(node, {}).get('packets_received', -1))

    probe.wait_for(lambda: all(received(n) >= k for n, k in expected.items()), timeout)
    lines, ok = [], True
    for node, want in expected.items():
        d = probe.diag(node)
        got = int(d.get('packets_received', 0)) if d else 0
        losses = {k: v for k, v in sorted(d.items()) if v not in ('0', '0.0') and (
            k.startswith(('packets_dropped', 'packets_lost')) or k == 'invalid_packets')}
        extra = ', '.join(f'{k} {v}' for k, v in losses.items()) or 'nothing dropped'
        if not d:
            extra = 'no /diagnostics received'
        if got == want and any(k.startswith('packets_lost') for k in losses):
            # every packet arrived, so a non-zero loss counter is itself wrong: show it
            extra += '; every packet arrived, so these counters overcount'
        lines.append(f'delivery: {node} received {got}/{want} packets ({extra})')
        # received includes packets the node's own queue dropped: those were not decided
        ok = ok and got == want and int(d.get('packets_dropped_queue_full', 0) or 0) == 0
    return lines, ok


def _bag_folder(args: argparse.Namespace) -> tuple[Path, Any]:
    """Where the bags go and the temporary folder to clean up afterwards: a new
    temporary folder with ``--no-cache`` (returned twice: as a path and to clean up),
    else the cache folder and None."""
    if args.no_cache:
        tmp = tempfile.TemporaryDirectory(prefix='lsn_ros_demo_')
        return Path(tmp.name), tmp
    return _cache_dir(args), None


def _node_specs(args: argparse.Namespace, obj_ckpt: str, slip_ckpt: str,
                objects_bag: Path, slip_bag: Path) -> dict[str, list[str]]:
    """The ROS arguments of the demo's four processes by name (``classifier``,
    ``slip_detector``, ``replay_objects``, ``replay_slip``): each replay publishes its
    bag under ``demo/<objects|slip>/`` and its node listens there; the replays wait
    for their subscribers (90 s at most) and start 1 s later."""
    o, s = f'{NS}/objects', f'{NS}/slip'
    return {
        'classifier': ['-p', f'checkpoint:={obj_ckpt}', '-p', 'grasp_mode:=topic',
                       '-r', f'tactile/events:={o}/tactile/events',
                       '-r', f'grasp_active:={o}/grasp_active'],
        'slip_detector': ['-p', f'checkpoint:={slip_ckpt}',
                          '-r', f'tactile/events:={s}/tactile/events'],
        'replay_objects': ['-r', '__node:=replay_objects', '-p', f'bag:={objects_bag}',
                           '-p', f'rate:={args.rate}', '-p', 'wait_subscribers:=1',
                           '-p', 'wait_label_subscribers:=1',
                           '-p', 'wait_grasp_subscribers:=1',
                           '-p', 'wait_timeout_s:=90.0', '-p', 'start_delay_s:=1.0',
                           '-r', f'tactile/events:={o}/tactile/events',
                           '-r', f'tactile/label:={o}/tactile/label',
                           '-r', f'grasp_active:={o}/grasp_active'],
        'replay_slip': ['-r', '__node:=replay_slip', '-p', f'bag:={slip_bag}',
                        '-p', 'rate:=1.0', '-p', 'wait_subscribers:=1',
                        '-p', 'wait_label_subscribers:=1',
                        '-p', 'wait_timeout_s:=90.0', '-p', 'start_delay_s:=1.0',
                        '-r', f'tactile/events:={s}/tactile/events',
                        '-r', f'tactile/label:={s}/tactile/label',
                        '-r', f'grasp_active:={s}/grasp_active'],
    }


def _monitor_probe(domain: int, mon: _Monitor) -> Any:
    """A probe on ``domain`` feeding ``mon``: the replayed labels, the classifier's
    running and final classes and the slip alarm (latched)."""
    from std_msgs.msg import Bool, String

    from lsn_ros.nodes.probe import Probe
    o, s = f'{NS}/objects', f'{NS}/slip'
    probe = Probe('lsn_demo', domain_id=domain)
    probe.subscribe(f'/{o}/tactile/label', String, callback=mon.on_label)
    probe.subscribe('/classifier/object_class', String, callback=mon.on_running, depth=1000)
    probe.subscribe('/classifier/final_class', String, callback=mon.on_final)
    probe.subscribe(f'/{s}/tactile/label', String, callback=mon.on_slip_label)
    probe.subscribe('/slip_detector/slip_alarm', Bool, latched=True, callback=mon.on_alarm)
    return probe


def _wait_for_replays(procs: dict[str, Any], deadline: float) -> None:
    """Return when both replays have exited, a model node has exited, or at
    ``deadline`` (``time.monotonic``), whichever comes first."""
    replays = [procs['replay_objects'], procs['replay_slip']]
    while time.monotonic() < deadline:
        if all(p.poll() is not None for p in replays):
            break
        dead = [n for n in ('classifier', 'slip_detector') if procs[n].poll() is not None]
        if dead:
            break
        time.sleep(0.1)


def _failed_exits(procs: dict[str, Any], log_dir: Path) -> int:
    """1, after printing each one and its log, when a process has exited with a
    non-zero code; else 0."""
    rc = 0
    for name, p in procs.items():
        if p.poll() is not None and p.returncode != 0:
            print(f'{name} exited with code {p.returncode}; log: {log_dir / name}.log')
            rc = 1
    return rc


def _run_graph(specs: dict[str, list[str]], env: dict[str, str], domain: int,
               mon: _Monitor, expected: dict[str, int], log_dir: Path, deadline: float,
               timeout: float, tmp: Any) -> tuple[int, list[str], bool]:
    """Start the processes of ``specs`` (logs in ``log_dir/<name>.log``) with ``mon``
    watching, wait for the replays (:func:`_wait_for_replays`) and the last final
    decision, and check delivery (:func:`delivery_report`). Stops every process and
    cleans ``tmp`` up (when not None) whatever happens.

    Returns:
        ``(rc, delivery lines, every packet delivered)``; rc is 1 when a process
        failed or ``deadline`` passed (``timeout`` s after the start), else 0.
    """
    from lsn_ros.nodes.probe import start_node, stop_node
    probe = _monitor_probe(domain, mon)
    procs: dict[str, Any] = {}
    files = []
    rc = 0
    delivered: list[str] = []
    all_delivered = False
    try:
        for name, ros_args in specs.items():
            node = 'replay' if name.startswith('replay') else name
            f = open(log_dir / f'{name}.log', 'w')
            files.append(f)
            procs[name] = start_node(node, *ros_args, env=env, log=f)
        _wait_for_replays(procs, deadline)
        # the last final decision arrives shortly after the last packet
        probe.wait_for(lambda: len(mon.preds) >= len(mon.truth), timeout=5.0)
        mon.finish()
        delivered, all_delivered = delivery_report(probe, expected)
        rc = _failed_exits(procs, log_dir)
        if time.monotonic() >= deadline:
            print(f'lsn-ros demo: timed out after {timeout:.0f} s')
            rc = 1
    finally:
        probe.close()
        for name, p in procs.items():
            code = stop_node(p)
            if code not in (0, None) and rc == 0:
                print(f'{name} exited with code {code}; log: {log_dir / name}.log')
                rc = 1
        for f in files:
            f.close()
        if tmp is not None:
            tmp.cleanup()
    return rc, delivered, all_delivered


def _conclude(mon: _Monitor, t_start: float, delivered: list[str], all_delivered: bool,
              rc: int, log_dir: Path) -> int:
    """Print the summary and delivery lines; the exit code: ``rc`` when not 0, else 1
    (saying why) when a node missed packets or a grasp got no decision, else 0."""
    text, complete = mon.summary()
    print(text + f' ({time.monotonic() - t_start:.0f} s)', flush=True)
    for line in delivered:
        print(line, flush=True)
    if not all_delivered and rc == 0:
        print('lsn-ros demo: a node did not receive every packet of its bag; node logs in '
              + str(log_dir))
        rc = 1
    if not complete and rc == 0:
        print('lsn-ros demo: not every grasp got a decision; node logs in ' + str(log_dir))
        rc = 1
    return rc


def run(args: argparse.Namespace) -> int:
    t_start = time.monotonic()
    from lsn_ros import rosenv
    domain = rosenv.isolate_this_process()
    env = rosenv.loopback_env(domain)
    from lsn_ros import serving
    from lsn_ros.checkpoint import CheckpointError, read_raw
    try:   # both checked before anything starts: one line, exit 2, on a bad path or file
        obj_ckpt = serving.resolve_checkpoint(args.objects_ckpt, 'objects')
        slip_ckpt = serving.resolve_checkpoint(args.slip_ckpt, 'slip')
        raw = read_raw(obj_ckpt)
        read_raw(slip_ckpt)
    except (FileNotFoundError, CheckpointError) as exc:
        print(f'lsn-ros demo: {exc}')
        return 2
    folder, tmp = _bag_folder(args)
    bin_s = float(raw['binning']['bin_duration_s'])
    objects_bag, slip_bag = make_bags(folder, seed=args.seed,
                                      grasps_per_class=args.grasps_per_class,
                                      slips_per_class=args.slips_per_class)
    from lsn_ros.data import bags
    n_grasps = len(bags.read_windows(objects_bag))
    n_slip = len(bags.read_windows(slip_bag))
    expected = {'classifier': count_packets(objects_bag),
                'slip_detector': count_packets(slip_bag)}
    print(f'lsn-ros demo: ROS domain {domain} (loopback only); bags in {folder}: '
          f'{n_grasps} grasps ({objects_bag.name}, replayed x{args.rate:g}), {n_slip} slip '
          f'windows ({slip_bag.name}, x1)', flush=True)
    print(f'  classifier: {Path(obj_ckpt).name}, slip_detector: {Path(slip_ckpt).name}; '
          'starting replay x2 + classifier + slip_detector as separate processes...',
          flush=True)
    log_dir = Path(args.log_dir) if args.log_dir else Path(tempfile.mkdtemp(
        prefix='lsn_ros_demo_logs_'))
    log_dir.mkdir(parents=True, exist_ok=True)
    specs = _node_specs(args, obj_ckpt, slip_ckpt, objects_bag, slip_bag)
    mon = _Monitor(args.rate, bin_s, 0.15, n_grasps)
    rc, delivered, all_delivered = _run_graph(specs, env, domain, mon, expected, log_dir,
                                              t_start + args.timeout, args.timeout, tmp)
    return _conclude(mon, t_start, delivered, all_delivered, rc, log_dir)
