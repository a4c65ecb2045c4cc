"""``lsn-ros bench <name>``: benchmarks that print speed ratios against naive references.

Each benchmark is a module ``lsn_ros.bench.<name>`` with ``add_arguments`` and ``run``.
Run them on a quiet machine: one concurrent job on 2 cores can slow a step many times
over.
"""
from __future__ import annotations

import argparse
import importlib

BENCHMARKS = {
    'models': 'training samples/s and inference ms per model vs a naive per-step model',
    'binning': 'events/s of batch and streaming binning vs a per-event loop',
    'live': 'decision latency p50/p99/p99.9 (3 runs, stage breakdown) and sustained event '
            'rate through Fast DDS',
    'soak': 'both nodes fed >= 10 min of sensor time: RSS growth, decisions made vs '
            'expected, losses',
}
PASS_THROUGH = True


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument('name', choices=sorted(BENCHMARKS),
                        help='; '.join(f'{k}: {v}' for k, v in BENCHMARKS.items()))


def run(args: argparse.Namespace) -> int:
    module = importlib.import_module(f'lsn_ros.bench.{args.name}')
    parser = argparse.ArgumentParser(prog=f'lsn-ros bench {args.name}',
                                     description=BENCHMARKS[args.name])
    module.add_arguments(parser)
    return int(module.run(parser.parse_args(args.extra)) or 0)
