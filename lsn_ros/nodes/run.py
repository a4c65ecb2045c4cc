"""``lsn-ros run <node> [args]``: the ``ros2 run lsn_ros <node>`` equivalent without a
ros2 CLI. Runs the node's ``main`` in this process with the remaining arguments."""
from __future__ import annotations

import argparse
import importlib
import sys

NODES = ('classifier', 'slip_detector', 'perception', 'managed_classifier',
         'managed_slip_detector', 'replay')
#: executable -> module in lsn_ros.nodes (default: the executable's name)
MODULES = {'managed_classifier': 'managed', 'managed_slip_detector': 'managed'}
PASS_THROUGH = True


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument('node', choices=NODES)


def run(args: argparse.Namespace) -> int:
    module = importlib.import_module(f'lsn_ros.nodes.{MODULES.get(args.node, args.node)}')
    main = getattr(module, f'main_{args.node}', None) or module.main
    sys.argv = [args.node, *args.extra]
    return int(main(sys.argv) or 0)
