#!/usr/bin/env python3
r"""Write the ROS params files ``config/<node>.yaml`` from the nodes' declared parameters.

Every parameter a node declares (``lsn_ros.nodes.common.COMMON_PARAMS`` and the node
module's ``PARAMS``) appears with its default and its description as a comment, in the
ROS 2 params-file format, so a user copies the file and edits values::

    lsn-ros run classifier --ros-args --params-file config/classifier.yaml
    ros2 run lsn_ros classifier --ros-args --params-file \
        $(ros2 pkg prefix lsn_ros)/share/lsn_ros/config/classifier.yaml

The node key is ``/**/<node>``: the file applies to the node under any namespace
(``-r __ns:=/left_hand``). ``test/test_packaging_manifest.py`` checks the files are in sync with
the code: after adding or changing a parameter, run ``python scripts/make_config.py``.
``--check`` exits 1 (and names the files) when a file is out of date.
"""
from __future__ import annotations

import argparse
import importlib
from pathlib import Path
import sys
import textwrap
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

#: params file name -> (node name, module that declares its PARAMS)
NODES = {
    'classifier': ('classifier', 'lsn_ros.nodes.classifier'),
    'slip_detector': ('slip_detector', 'lsn_ros.nodes.slip_detector'),
}
WIDTH = 92


def node_params(module_name: str) -> list[Any]:
    """The :class:`~lsn_ros.nodes.common.Param` s a node declares, in declaration order
    (common ones first; a node's own definition of a name replaces the common one, as in
    ``EventNode``)."""
    from lsn_ros.nodes.common import COMMON_PARAMS
    module = importlib.import_module(module_name)
    params: dict[str, Any] = {}
    for p in (*COMMON_PARAMS, *module.PARAMS):
        params[p.name] = p
    return list(params.values())


def yaml_value(value: Any) -> str | None:
    """A default as YAML that both PyYAML and ROS' rcl_yaml_param_parser read back with
    the declared type; None if the params-file format cannot say it (an empty list has
    no element type)."""
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        text = f'{value:.12g}'
        if 'e' in text and '.' not in text.split('e')[0]:
            mant, exp = text.split('e')
            text = f'{mant}.0e{exp}'
        elif '.' not in text and 'e' not in text and 'n' not in text:
            text += '.0'
        return text
    if isinstance(value, str):
        return "'" + value.replace("'", "''") + "'"
    if isinstance(value, (list, tuple)):
        if not value:
            return None
        return '[' + ', '.join(yaml_value(v) or '' for v in value) + ']'
    raise TypeError(f'no params-file form for {value!r}')


def _comment(p: Any) -> list[str]:
    notes = []
    if p.choices:
        notes.append('one of: ' + ', '.join(p.choices))
    if p.lo is not None and not isinstance(p.default, bool):
        notes.append(f'range [{p.lo:g}, {p.hi:g}]')
    notes.append('read-only: set at start' if p.read_only else 'can change at runtime')
    text = f'{p.description} ({"; ".join(notes)})'
    return textwrap.wrap(text, WIDTH - 8, initial_indent='    # ', subsequent_indent='    # ')


def render(file_stem: str) -> str:
    """The text of ``config/<file_stem>.yaml``."""
    node, module_name = NODES[file_stem]
    lines = [
        f'# ROS 2 parameters of the lsn_ros {node} node, with their defaults.',
        f'# Generated from {module_name}.PARAMS and lsn_ros.nodes.common.COMMON_PARAMS by',
        '# scripts/make_config.py: do not edit here, copy the file and change what you need:',
        f'#   ros2 run lsn_ros {node} --ros-args --params-file my_{file_stem}.yaml',
        f'#   lsn-ros run {node} --ros-args --params-file my_{file_stem}.yaml',
        '# /**/ matches any namespace. QoS of a topic can be overridden here too, as',
        '# qos_overrides.<topic>.<subscription|publisher>.<policy> (see README "QoS").',
        f'/**/{node}:',
        '  ros__parameters:',
    ]
    for p in node_params(module_name):
        lines += _comment(p)
        value = yaml_value(p.default)
        if value is None:
            lines.append(f'    # {p.name}: []  (empty by default; give a non-empty list)')
        else:
            lines.append(f'    {p.name}: {value}')
    return '\n'.join(lines) + '\n'


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--check', action='store_true',
                        help='write nothing; exit 1 if a file is missing or out of date')
    parser.add_argument('--out', default=str(ROOT / 'config'), help='output folder')
    args = parser.parse_args(argv)
    out = Path(args.out)
    stale = []
    for stem in NODES:
        path = out / f'{stem}.yaml'
        text = render(stem)
        if args.check:
            if not path.is_file() or path.read_text() != text:
                stale.append(str(path))
            continue
        out.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
        print(f'wrote {path}')
    if stale:
        print('out of date (run python scripts/make_config.py): ' + ', '.join(stale),
              file=sys.stderr)
        return 1
    return 0


if __name__ == '__main__':
    sys.exit(main())
