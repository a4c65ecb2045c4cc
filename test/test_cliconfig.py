"""``lsn_ros.cliconfig``: the training CLI explains itself: defaults and help for every option
of train / crossval / eval, one checkpoint option name (old names kept), ``--config`` /
``--print-config`` round trips, ``--log-dir`` metrics and plots, confusion counts.

The training runs use the tiny registered model of ``test/helpers/train_tiny_model.py``.
"""
from __future__ import annotations

import argparse
import importlib
from pathlib import Path
import sys

import numpy as np
import pytest
import yaml

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from helpers.train_tiny_model import make_tensor_set  # noqa: E402

from lsn_ros import cli  # noqa: E402
from lsn_ros.checkpoint import read_raw  # noqa: E402
from lsn_ros.cliconfig import DefaultsHelpFormatter, parse_with_config  # noqa: E402
from lsn_ros.runlog import METRIC_COLUMNS, read_metrics_csv  # noqa: E402

COMMANDS = ('train', 'crossval', 'eval')


def _parser(command: str) -> argparse.ArgumentParser:
    """The parser ``lsn-ros COMMAND`` builds (as :func:`lsn_ros.cli.main` does)."""
    module = importlib.import_module(cli.SUBCOMMANDS[command][0])
    p = argparse.ArgumentParser(prog=f'lsn-ros {command}',
                                formatter_class=DefaultsHelpFormatter)
    module.add_arguments(p)
    return p


def _write_tsg(folder: Path, n_per_class: int = 8) -> Path:
    ds = make_tensor_set(n_per_class=n_per_class)
    folder.mkdir(parents=True)
    for i in range(len(ds)):
        np.save(folder / f'sample_{i}_label_{int(ds.y[i])}.npy',
                ds.x[i].numpy().astype(np.float32))
    return folder


@pytest.fixture(scope='module')
def tsg(tmp_path_factory):
    return _write_tsg(tmp_path_factory.mktemp('cli') / 'tsg')


@pytest.mark.parametrize('command', COMMANDS)
def test_help_lists_every_option_with_help_and_default(command, capsys):
    p = _parser(command)
    fmt = DefaultsHelpFormatter(p.prog)
    options = [a for a in p._actions if a.option_strings and a.dest != 'help']
    assert len(options) > 15
    for a in options:
        assert a.help and a.help.strip(), f'{command} {a.option_strings}: no help text'
        shown = fmt._get_help_string(a)
        if not (a.default is None or a.default is False or a.default == []):
            assert 'default' in shown.lower(), f'{command} {a.option_strings}: no default'
    with pytest.raises(SystemExit) as exc:
        cli.main([command, '--help'])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    for a in options:
        for opt in a.option_strings:
            assert opt in out, f'lsn-ros {command} --help does not show {opt}'
    import re
    assert re.search(r'\(default:\s+(0|32)\)', out)  # --seed 0 (train, crossval), eval 32


@pytest.mark.parametrize('command, old', [('train', '--out'), ('crossval', '--save-ckpt'),
                                          ('eval', '--ckpt')])
def test_one_checkpoint_option_old_names_kept(command, old, tsg):
    p = _parser(command)
    base = {'train': ['--tactilesgnet', str(tsg), '--model', 'test_tiny'],
            'crossval': ['--tactilesgnet', str(tsg), '--model', 'test_tiny', '--json', 'x'],
            'eval': ['--tactilesgnet', str(tsg)]}[command]
    new = p.parse_args(base + ['--checkpoint', 'a.pt'])
    alias = p.parse_args(base + [old, 'a.pt'])
    assert new.checkpoint == alias.checkpoint == 'a.pt'
    assert vars(new) == vars(alias)


def test_progress_flags_both_spellings_on_train_and_crossval(tsg):
    tr, cv = _parser('train'), _parser('crossval')
    t = ['--tactilesgnet', str(tsg), '--model', 'test_tiny', '--checkpoint', 'a.pt']
    c = ['--tactilesgnet', str(tsg), '--model', 'test_tiny', '--json', 'x']
    assert tr.parse_args(t).progress is True and cv.parse_args(c).progress is False
    assert tr.parse_args(t + ['--no-progress']).progress is False
    assert cv.parse_args(c + ['--progress']).progress is True
    assert cv.parse_args(c + ['--no-progress']).progress is False
    for p in (tr, cv):  # --help shows the default of the pair, True or False
        a = next(a for a in p._actions if a.dest == 'progress')
        assert '(default: %(default)s)' in DefaultsHelpFormatter(p.prog)._get_help_string(a)


def _body(text: str) -> list[str]:
    """The YAML lines of a printed config (its comment header aside)."""
    return [line for line in text.splitlines() if not line.startswith('#')]


def _printed(argv, capsys) -> str:
    assert cli.main(argv) == 0
    return capsys.readouterr().out


@pytest.mark.parametrize('command', COMMANDS)
def test_print_config_round_trips_through_config(command, tsg, tmp_path, capsys):
    argv = {'train': ['--model', 'test_tiny', '--checkpoint', str(tmp_path / 'm.pt'),
                      '--epochs', '2', '--lr', '0.0125', '--model-arg', 'hidden=4',
                      '--dropout', '0.1', '--seed', '3', '--no-progress', '--val-frac',
                      '0.25', '--precision', 'fp32'],
            'crossval': ['--model', 'test_tiny', '--json', str(tmp_path / 'cv.json'),
                         '--splits', '2', '--select', 'val', '--spike-drop', '0.05',
                         '--rounds', '0', '1', '--seed', '4'],
            'eval': ['--checkpoint', str(tmp_path / 'm.pt'), '--no-timesteps',
                     '--on-threshold', '0.7', '--decision', 'window']}[command]
    argv = [command, '--tactilesgnet', str(tsg)] + argv
    text = _printed(argv + ['--print-config'], capsys)
    cfg = yaml.safe_load(text)
    f = tmp_path / 'recipe.yaml'
    f.write_text(text)
    again = _printed([command, '--config', str(f), '--print-config'], capsys)
    assert _body(again) == _body(text) and len(_body(text)) > 20
    # the file holds the options, the model's recipe resolved
    p = _parser(command)
    assert vars(parse_with_config(p, ['--config', str(f)])) == {
        **vars(parse_with_config(p, argv[1:])), **{k: v for k, v in cfg.items()},
        'config': str(f)}
    if command == 'train':
        assert cfg['epochs'] == 2 and cfg['lr'] == 0.0125 and cfg['seed'] == 3
        assert cfg['lr_step'] == 3 and cfg['optimizer'] == 'adam'  # the model's recipe
        assert cfg['precision'] == 'fp32' and cfg['progress'] is False
        assert cfg['model_arg'] == ['hidden=4'] and cfg['tactilesgnet'] == str(tsg)
    if command == 'crossval':
        assert cfg['rounds'] == [0, 1] and cfg['select'] == 'val' and cfg['epochs'] == 6
    if command == 'eval':
        assert cfg['on_threshold'] == 0.7 and cfg['no_timesteps'] is True


def test_flags_override_the_config_file(tsg, tmp_path, capsys):
    f = tmp_path / 'r.yaml'
    f.write_text(yaml.safe_dump({'tactilesgnet': str(tsg), 'model': 'test_tiny',
                                 'checkpoint': 'a.pt', 'epochs': 5, 'lr': 0.1,
                                 'model_arg': {'hidden': 6}, 'progress': False,
                                 'batch-size': 4}))
    p = _parser('train')
    a = parse_with_config(p, ['--config', str(f), '--epochs', '2', '--bags', 'b1', 'b2',
                              '--model-arg', 'hidden=3', '--progress'])
    assert a.epochs == 2 and a.lr == 0.1 and a.batch_size == 4 and a.checkpoint == 'a.pt'
    assert a.bags == ['b1', 'b2'] and a.tactilesgnet is None  # the other data source wins
    assert a.model_arg == ['hidden=6', 'hidden=3'] and a.progress is True
    from lsn_ros.train import parse_model_args
    assert parse_model_args(a.model_arg) == {'hidden': 3}
    f.write_text('model: test_tiny\nepoch: 3\n')
    with pytest.raises(SystemExit) as exc:
        parse_with_config(p, ['--config', str(f)])
    assert exc.value.code == 2
    assert "unknown option(s) ['epoch']" in capsys.readouterr().err


def test_log_dir_train_writes_a_metrics_row_per_epoch(tsg, tmp_path, capsys):
    ck, logs = tmp_path / 'm.pt', tmp_path / 'logs'
    assert cli.main(['train', '--tactilesgnet', str(tsg), '--model', 'test_tiny',
                     '--checkpoint', str(ck), '--epochs', '4', '--val-frac', '0.25',
                     '--no-progress', '--log-dir', str(logs)]) == 0
    err = capsys.readouterr().err
    assert 'precision fp32' in err  # the choice and its reason are printed
    rows = read_metrics_csv(logs / 'metrics.csv')
    hist = read_raw(ck)['provenance']['history']
    assert [r['epoch'] for r in rows] == [1, 2, 3, 4]
    assert list(rows[0]) == [c for c in METRIC_COLUMNS if c != 'test_acc']
    for r, h in zip(rows, hist):
        assert r['loss'] == pytest.approx(h['loss'], rel=1e-12)
        assert r['val_acc'] == pytest.approx(h['val_acc']) and r['lr'] == h['lr']
    assert [r['lr'] for r in rows] == pytest.approx([0.05] * 3 + [0.025])  # x0.5 after 3
    assert (logs / 'curves.png').stat().st_size > 1000
    prov = read_raw(ck)['provenance']
    assert prov['precision_choice']['precision'] == 'fp32'
    # the run's config.yaml trains the same recipe again
    text = (logs / 'config.yaml').read_text()
    assert yaml.safe_load(text)['epochs'] == 4
    assert cli.main(['train', '--config', str(logs / 'config.yaml'),
                     '--checkpoint', str(tmp_path / 'again.pt')]) == 0
    again = read_raw(tmp_path / 'again.pt')['provenance']['history']
    assert [e['loss'] for e in again] == [e['loss'] for e in hist]


def test_log_dir_crossval_rows_per_round_and_epoch(tsg, tmp_path):
    logs = tmp_path / 'cv'
    assert cli.main(['crossval', '--tactilesgnet', str(tsg), '--model', 'test_tiny',
                     '--splits', '2', '--epochs', '2', '--json', str(tmp_path / 'cv.json'),
                     '--log-dir', str(logs)]) == 0
    rows = read_metrics_csv(logs / 'metrics.csv')
    assert [(r['round'], r['epoch']) for r in rows] == [(0, 1), (0, 2), (1, 1), (1, 2)]
    assert list(rows[0]) == ['round', 'epoch', 'loss', 'train_acc', 'test_acc', 'lr', 'time_s']
    assert all(r['test_acc'] is not None for r in rows)
    assert (logs / 'curves.png').is_file() and (logs / 'config.yaml').is_file()
    import json
    rep = json.loads((tmp_path / 'cv.json').read_text())
    assert rep['precision_choice']['requested'] == 'fp32'
    assert [r['loss'] for r in rows[2:]] == [e['loss'] for e in rep['histories'][1]]


def test_confusion_plot_writes_the_count_in_each_cell(tmp_path, monkeypatch):
    import matplotlib.axes
    from lsn_ros.evaluate import plot_confusion
    texts = []
    real = matplotlib.axes.Axes.text

    def spy(self, x, y, s, *a, **kw):
        texts.append((int(round(y)), int(round(x)), s))
        return real(self, x, y, s, *a, **kw)
    monkeypatch.setattr(matplotlib.axes.Axes, 'text', spy)
    conf = [[5, 1, 0], [0, 7, 2], [3, 0, 9]]
    plot_confusion({'confusion': conf, 'classes': ['a', 'b', 'c'], 'accuracy': 0.7},
                   tmp_path / 'c.png')
    assert sorted(texts) == sorted((i, j, str(n)) for i, row in enumerate(conf)
                                   for j, n in enumerate(row))
    assert (tmp_path / 'c.png').is_file()


def test_log_dir_of_a_jobs_run_holds_every_round(tsg, tmp_path):
    """--jobs workers write no logs of their own; the merged report's histories are."""
    logs = tmp_path / 'cv'
    assert cli.main(['crossval', '--tactilesgnet', str(tsg), '--model', 'test_tiny',
                     '--plugin', 'helpers.train_tiny_model', '--splits', '2', '--epochs', '1',
                     '--json', str(tmp_path / 'cv.json'), '--jobs', '2',
                     '--log-dir', str(logs)]) == 0
    rows = read_metrics_csv(logs / 'metrics.csv')
    assert [(r['round'], r['epoch']) for r in rows] == [(0, 1), (1, 1)]
    assert sorted(p.name for p in logs.iterdir()) == ['config.yaml', 'curves.png',
                                                      'metrics.csv']
