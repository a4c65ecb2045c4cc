"""The one ``lsn-ros`` command.

Each subcommand lives in its own module that defines ``add_arguments(parser)`` and
``run(args) -> int``; modules are imported only when their subcommand runs, so
``lsn-ros --help`` starts fast (no torch import).
"""
from __future__ import annotations

import argparse
import importlib
import sys

# name -> (module, one-line help). The module owns its arguments.
SUBCOMMANDS: dict[str, tuple[str, str]] = {
    'convert': ('lsn_ros.data.convert', 'convert tactile datasets (TactileSGNet .npy, '
                'VT-SNN ACES / tact.pt) into rosbag2 bags'),
    'synth': ('lsn_ros.data.synth', 'write bags from the synthetic NeuTouch-like sensor'),
    'data': ('lsn_ros.data.fetch', 'fetch public datasets (ev-objects) into the data cache, '
             'sha256 checked; say where they are'),
    'train': ('lsn_ros.train', 'train a model from bags into a self-describing checkpoint'),
    'ensemble': ('lsn_ros.ensemble', 'combine trained checkpoints of one architecture into '
                 'one seed-ensemble checkpoint (the mean of their scores)'),
    'crossval': ('lsn_ros.crossval', 'k-round stratified 80/20 cross-validation'),
    'compare': ('lsn_ros.compare', 'paired comparison of crossval records against a '
                'baseline (the anchor) on the same rounds: differences, t and '
                'bootstrap intervals'),
    'eval': ('lsn_ros.evaluate', 'evaluate a checkpoint on bags (accuracy, confusion, '
             'timestep-wise accuracy)'),
    'energy': ('lsn_ros.energy', 'SynOps / energy table from measured spike rates'),
    'checkpoint': ('lsn_ros.checkpoint', 'verify checkpoints (content hash, config, finite '
                   'weights) or reseal old ones with a content hash'),
    'bag': ('lsn_ros.data.seal', 'verify lsn_ros bags (content digest, message counts) or '
            'reseal one after a deliberate edit, saying what changed'),
    'bench': ('lsn_ros.bench', 'benchmarks: models, binning, live, soak'),
    'demo': ('lsn_ros.demo', 'live demo: replay + classifier + slip_detector'),
    'run': ('lsn_ros.nodes.run', 'run a node without the ros2 CLI: '
            'lsn-ros run classifier|slip_detector|perception|managed_classifier|'
            'managed_slip_detector|replay [--ros-args ...]'),
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog='lsn-ros',
        description='Event-driven tactile perception with location spiking neurons.')
    sub = parser.add_subparsers(dest='command', metavar='COMMAND')
    for name, (_, help_) in SUBCOMMANDS.items():
        sub.add_parser(name, help=help_, add_help=False)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    if not argv or argv[0] in ('-h', '--help') or argv[0] not in SUBCOMMANDS:
        if argv and argv[0] not in ('-h', '--help'):
            parser.parse_args(argv)  # prints the usage error for an unknown command
        parser.print_help()
        return 0 if not argv or argv[0] in ('-h', '--help') else 2
    name, rest = argv[0], argv[1:]
    module_name, help_ = SUBCOMMANDS[name]
    try:
        module = importlib.import_module(module_name)
    except ModuleNotFoundError as exc:
        if exc.name and module_name.startswith(exc.name):
            print(f'lsn-ros {name}: not available in this build ({exc.name} missing)',
                  file=sys.stderr)
            return 2
        raise
    pass_through = getattr(module, 'PASS_THROUGH', False)
    # A pass-through command (bench, run) hands everything after its first positional to
    # the next parser, so '-h' there must reach that parser, not this one.
    from .cliconfig import DefaultsHelpFormatter, parse_with_config
    sub_parser = argparse.ArgumentParser(prog=f'lsn-ros {name}', description=help_,
                                         add_help=not pass_through,
                                         formatter_class=DefaultsHelpFormatter)
    module.add_arguments(sub_parser)
    if pass_through:
        if not rest or rest[0] in ('-h', '--help'):
            sub_parser.print_help()
            return 0 if rest else 2
        args, extra = sub_parser.parse_known_args(rest[:1])
        args.extra = rest[1:]
    elif getattr(module, 'CONFIG_FILE', False):  # --config FILE, --print-config
        args = parse_with_config(sub_parser, rest)
    else:
        args = sub_parser.parse_args(rest)
    try:
        return int(module.run(args) or 0)
    except KeyboardInterrupt:
        return 130


if __name__ == '__main__':
    sys.exit(main())
