"""``lsn-ros run <node> [args]``: the ``ros2 run lsn_ros <node>`` equivalent without a
ros2 CLI. Runs the node's ``main`` in this process with the remaining arguments."""
from __future__ import annotations

import argparse
import importlib
import sys

NODES = ('classifier', 'slip_detector', 'replay')
PASS_THROUGH = True


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument('node', choices=NODES)


def run(args: argparse.Namespace) -> int:
    module = importlib.import_module(f'lsn_ros.nodes.{args.node}')
    sys.argv = [args.node, *args.extra]
    return int(module.main(sys.argv) or 0)
