"""``lsn-ros demo`` (placeholder until the live nodes land): shows the CLI."""
from __future__ import annotations

import argparse


def add_arguments(parser: argparse.ArgumentParser) -> None:
    del parser


def run(args: argparse.Namespace) -> int:
    from lsn_ros import cli
    cli.build_parser().print_help()
    return 0
