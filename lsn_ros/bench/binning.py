"""``lsn-ros bench binning``: events/s of batch and streaming binning vs a naive loop.

Random NeuTouch-like streams (78 taxels, 2 polarities) are binned three ways —
:func:`~lsn_ros.data.binning.bin_events` (one vectorised ``np.bincount``),
:class:`~lsn_ros.data.binning.StreamBinner` fed packet by packet, and
:func:`~lsn_ros.data.binning.bin_events_naive` (one Python step per event) — and the
results are asserted equal before any number is printed. Also timed: decoding
PointCloud2 packets into events (``msg_adapters.pointcloud``), the step before binning
in a node. Goal: ≥ 10⁶ events/s. Run on a quiet machine; report the load.
"""
from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np

from lsn_ros.data.binning import bin_events, bin_events_naive, BinningConfig, StreamBinner
from msg_adapters.events import make_events
from msg_adapters.pointcloud import events_to_pointcloud2, pointcloud2_to_events
from msg_adapters.types import rosbags_types

GOAL = 1e6


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument('--events', type=int, default=2_000_000, help='events in the stream')
    parser.add_argument('--seconds', type=float, default=20.0, help='stream duration')
    parser.add_argument('--bin-duration', type=float, default=0.02)
    parser.add_argument('--packet-ms', type=float, default=10.0, help='packet duration')
    parser.add_argument('--naive-events', type=int, default=200_000,
                        help='events timed through the per-event loop')
    parser.add_argument('--repeat', type=int, default=3, help='best of N')
    parser.add_argument('--seed', type=int, default=0)
    parser.add_argument('--json', default=None, help='also write results to this file')


def _best(fn, repeat):
    best, out = float('inf'), None
    for _ in range(repeat):
        t = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t)
    return best, out


def run(args: argparse.Namespace) -> int:
    rng = np.random.default_rng(args.seed)
    n = args.events
    span = int(args.seconds * 1e9)
    ev = make_events(np.sort(rng.integers(0, span, n)), rng.integers(0, 78, n),
                     rng.integers(0, 2, n))
    cfg = BinningConfig(args.bin_duration, threshold=1, n_taxels=78)
    T = span // cfg.bin_ns
    packet_ns = int(args.packet_ms * 1e6)
    cuts = np.searchsorted(ev['t'], np.arange(packet_ns, span, packet_ns))
    packets = np.split(ev, cuts)

    t_batch, x_batch = _best(lambda: bin_events(ev, cfg, 0, n_bins=T), args.repeat)

    def stream():
        sb = StreamBinner(cfg)
        sb.reset(0)
        out = [sb.push(p) for p in packets]
        out.append(sb.advance_to(T * cfg.bin_ns))
        return np.concatenate(out)
    t_stream, x_stream = _best(stream, args.repeat)
    assert x_stream.shape[0] == T, (x_stream.shape, T)
    np.testing.assert_array_equal(x_stream.transpose(1, 2, 0), x_batch)

    m = min(args.naive_events, n)
    sub = ev[:m]
    T_sub = int(sub['t'][-1]) // cfg.bin_ns + 1
    t_naive, x_naive = _best(lambda: bin_events_naive(sub, cfg, 0, n_bins=T_sub), 1)
    np.testing.assert_array_equal(x_naive, bin_events(sub, cfg, 0, n_bins=T_sub))

    types = rosbags_types()
    msgs = [events_to_pointcloud2(p, types, frame_id='tactile', stamp_ns=int(p['t'][0]))
            for p in packets if p.shape[0]]
    t_dec, dec = _best(lambda: [pointcloud2_to_events(msg) for msg in msgs], args.repeat)
    np.testing.assert_array_equal(np.concatenate(dec), ev)

    rows = {
        'batch bin_events': n / t_batch,
        f'StreamBinner ({args.packet_ms:g} ms packets, {n / len(packets):.0f} ev)':
            n / t_stream,
        'naive per-event loop': m / t_naive,
        'PointCloud2 decode': n / t_dec,
    }
    naive = m / t_naive
    print(f'binning {n} events, {T} bins of {cfg.bin_duration_s * 1e3:g} ms, 78 taxels x 2 '
          f'(cpu count {os.cpu_count()}, load avg {os.getloadavg()[0]:.2f}); results equal')
    print(f'{"method":<44} {"events/s":>14} {"vs naive":>9}  goal 1e6')
    for k, v in rows.items():
        print(f'{k:<44} {v:>14,.0f} {v / naive:>8.1f}x  {"ok" if v >= GOAL else "below"}')
    if args.json:
        with open(args.json, 'w') as fh:
            json.dump({'events': n, 'bins': T, 'events_per_s': rows,
                       'load_avg_1min': os.getloadavg()[0]}, fh, indent=1)
    return 0
