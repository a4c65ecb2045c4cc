"""Command lines that explain themselves and recipes kept in a file.

* :class:`DefaultsHelpFormatter`: ``--help`` shows every option's default;
* ``--config FILE.yaml`` / ``--print-config`` (:func:`add_config_flags`,
  :func:`parse_with_config`, :func:`dump_config`): a YAML mapping of option names (the
  ``dest`` of each option, e.g. ``batch_size``; ``batch-size`` is read too) to values is
  read as if its options stood on the command line *before* the ones given there, so a
  flag on the command line overrides the file. ``--print-config`` prints the effective
  options as such a file and exits: ``--config`` reads it back to the same options.

Imports no torch.
"""
from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any, Sequence

#: options a config file never holds (they say what to do with the file itself)
NOT_RECORDED = ('help', 'config', 'print_config')


class DefaultsHelpFormatter(argparse.HelpFormatter):
    """Adds ``(default: X)`` to an option's help, unless the help already names its
    default or the default is nothing to show (None, False, an empty list); an
    ``--x / --no-x`` pair always shows it."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ''
        if isinstance(action, argparse.BooleanOptionalAction) and '%(default)' not in text:
            return text + ' (default: %(default)s)'  # both spellings, either default
        d = action.default
        if ('%(default)' in text or 'default' in text.lower() or not action.option_strings
                or d is None or d is False or d == argparse.SUPPRESS or d == []):
            return text
        return text + ' (default: %(default)s)'


def add_config_flags(p: argparse.ArgumentParser, what: str) -> None:
    """``--config FILE`` and ``--print-config`` (read by :func:`parse_with_config`)."""
    g = p.add_argument_group('recipe file')
    g.add_argument('--config', default=None, metavar='FILE.yaml',
                   help=f'read the {what} options from this YAML file (as printed by '
                        '--print-config); options given on the command line override it')
    g.add_argument('--print-config', action='store_true',
                   help='print the effective options as YAML (for --config) and exit')


def recorded_actions(parser: argparse.ArgumentParser) -> list[argparse.Action]:
    """The parser's options a config file holds: one action per ``dest``, in order."""
    out, seen = [], set()
    for a in parser._actions:
        if (not a.option_strings or a.dest in NOT_RECORDED or a.dest == argparse.SUPPRESS
                or a.dest in seen):
            continue
        seen.add(a.dest)
        out.append(a)
    return out


def load_config(path: str | Path) -> dict[str, Any]:
    """The mapping in YAML file ``path`` (keys with ``-`` read as ``_``).

    Raises:
        ValueError: the file cannot be read or holds no mapping.
    """
    import yaml
    try:
        data = yaml.safe_load(Path(path).read_text())
    except (OSError, yaml.YAMLError) as exc:
        raise ValueError(f'cannot read config {path}: {exc}') from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ValueError(f'config {path} must be a mapping of option names to values, '
                         f'got a {type(data).__name__}')
    return {str(k).replace('-', '_'): v for k, v in data.items()}


def _text(v: Any) -> str:
    return repr(v) if isinstance(v, float) else str(v)


def _tokens(a: argparse.Action, value: Any) -> list[str]:
    """The command-line tokens that give option ``a`` the value ``value``."""
    opt = next((o for o in a.option_strings if o.startswith('--')), a.option_strings[0])
    if value is None:
        return []
    if isinstance(a, argparse.BooleanOptionalAction):
        return [a.option_strings[0] if value else '--no-' + a.option_strings[0][2:]]
    if isinstance(a, argparse._StoreTrueAction):
        return [opt] if value else []
    if isinstance(a, argparse._StoreFalseAction):
        return [] if value else [opt]
    if isinstance(a, argparse._AppendAction):
        items = value if isinstance(value, (list, tuple)) else [value]
        return [f'{opt}={_text(v)}' for v in items]
    if a.nargs in ('+', '*') or isinstance(a.nargs, int):
        items = value if isinstance(value, (list, tuple)) else [value]
        return [opt] + [_text(v) for v in items]
    return [f'{opt}={_text(value)}']


def _given(a: argparse.Action, argv: Sequence[str]) -> bool:
    """True when one of ``a``'s option strings stands in ``argv``."""
    return any(t == o or t.startswith(o + '=') for t in argv for o in a.option_strings)


def config_argv(parser: argparse.ArgumentParser, cfg: dict[str, Any],
                argv: Sequence[str], source: str = 'config') -> list[str]:
    """Command-line tokens for config ``cfg``, to stand before ``argv``. A member of a
    mutually exclusive group is left out when ``argv`` gives another member.

    Raises:
        ValueError: a key that names no option of ``parser``.
    """
    by_dest = {a.dest: a for a in recorded_actions(parser)}
    unknown = sorted(set(cfg) - set(by_dest))
    if unknown:
        raise ValueError(f'{source}: unknown option(s) {unknown}; known: {sorted(by_dest)}')
    overridden = set()
    for grp in parser._mutually_exclusive_groups:
        if any(_given(a, argv) for a in grp._group_actions):
            overridden |= {a.dest for a in grp._group_actions if not _given(a, argv)}
    out: list[str] = []
    for dest, value in cfg.items():
        if dest in overridden:
            continue
        a = by_dest[dest]
        if isinstance(a, argparse._AppendAction) and isinstance(value, dict):
            import json
            value = [f'{k}={json.dumps(v)}' for k, v in value.items()]
        out += _tokens(a, value)
    return out


def parse_with_config(parser: argparse.ArgumentParser,
                      argv: Sequence[str] | None) -> argparse.Namespace:
    """``parser.parse_args`` with ``--config FILE`` read first (command-line options win);
    with ``--print-config`` no option is required. Errors exit through ``parser.error``
    (usage and a one-line message, status 2)."""
    import sys
    argv = list(sys.argv[1:] if argv is None else argv)
    pre = argparse.ArgumentParser(add_help=False)
    pre.add_argument('--config', default=None)
    pre.add_argument('--print-config', action='store_true')
    known, _ = pre.parse_known_args(argv)
    tokens: list[str] = []
    if known.config:
        try:
            tokens = config_argv(parser, load_config(known.config), argv, known.config)
        except ValueError as exc:
            parser.error(str(exc))
    if known.print_config:
        for a in parser._actions:
            a.required = False
        for grp in parser._mutually_exclusive_groups:
            grp.required = False
    return parser.parse_args(tokens + argv)


def config_dict(parser: argparse.ArgumentParser, args: argparse.Namespace,
                resolved: dict[str, Any] | None = None) -> dict[str, Any]:
    """The effective options of ``args`` as a config mapping (``resolved`` replaces the
    values of the options left at ``None``, e.g. the model's recipe defaults)."""
    out = {}
    for a in recorded_actions(parser):
        v = getattr(args, a.dest, None)
        if v is None and resolved and resolved.get(a.dest) is not None:
            v = resolved[a.dest]
        out[a.dest] = list(v) if isinstance(v, tuple) else v
    return out


def dump_config(cfg: dict[str, Any], *, header: Sequence[str] = ()) -> str:
    """YAML text of ``cfg`` that :func:`load_config` reads back to ``cfg``, after
    ``header`` lines as comments."""
    import yaml
    body = yaml.safe_dump(cfg, sort_keys=False, default_flow_style=False, width=99)
    return ''.join(f'# {h}\n' for h in header) + body
