"""A training run's log folder (``--log-dir DIR`` of ``lsn-ros train`` / ``crossval``).

* ``metrics.csv``: one row per epoch, columns :data:`METRIC_COLUMNS` (``val_acc`` /
  ``test_acc`` only when the run logs them; ``round`` first for crossval), rewritten
  atomically after every epoch so a stopped run leaves the epochs it finished;
* ``curves.png``: loss and accuracies against the epoch (one line per round);
* ``config.yaml``: the command's effective options (:mod:`lsn_ros.cliconfig`), which
  ``--config`` reads back.

Imports no torch; matplotlib only when a plot is drawn.
"""
from __future__ import annotations

import csv
import io
import os
from pathlib import Path
from typing import Any, Sequence

#: the per-epoch columns, in order: 1-based epoch, mean training loss, training accuracy,
#: validation / test accuracy (when logged), learning rate of the epoch, seconds it took
METRIC_COLUMNS = ('epoch', 'loss', 'train_acc', 'val_acc', 'test_acc', 'lr', 'time_s')
_ALWAYS = ('epoch', 'loss', 'train_acc', 'lr', 'time_s')


def metrics_columns(rows: Sequence[dict[str, Any]], lead: Sequence[str] = ()) -> list[str]:
    """The CSV header for ``rows``: ``lead``, then :data:`METRIC_COLUMNS` without the
    accuracies no row has."""
    return list(lead) + [c for c in METRIC_COLUMNS
                         if c in _ALWAYS or any(r.get(c) is not None for r in rows)]


def write_metrics_csv(rows: Sequence[dict[str, Any]], path: str | os.PathLike, *,
                      lead: Sequence[str] = ()) -> Path:
    """Write ``rows`` (``History.epochs`` dicts, plus the ``lead`` keys) as CSV.

    Args:
        rows: one dict per epoch with the :data:`METRIC_COLUMNS` keys it has.
        path: the file; parents are created, the write is atomic.
        lead: extra first columns every row has (e.g. ``('round',)``).

    Returns:
        ``path``.
    """
    cols = metrics_columns(rows, lead)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator='\n')
    w.writerow(cols)
    for r in rows:
        w.writerow(['' if r.get(c) is None else r[c] for c in cols])
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + '.tmp')
    tmp.write_text(buf.getvalue())
    os.replace(tmp, path)
    return path


def read_metrics_csv(path: str | os.PathLike) -> list[dict[str, float | int | None]]:
    """The rows of a :func:`write_metrics_csv` file (numbers parsed, empty cells None)."""
    out = []
    with open(path, newline='') as f:
        for r in csv.DictReader(f):
            out.append({k: (None if v == '' else int(v) if k in ('epoch', 'round')
                            else float(v)) for k, v in r.items()})
    return out


def plot_curves(rows: Sequence[dict[str, Any]], path: str | os.PathLike, *,
                title: str = '', group: str | None = None) -> Path:
    """``curves.png``: loss (left) and the logged accuracies (right) against the epoch.

    Args:
        rows: epoch rows as for :func:`write_metrics_csv`.
        path: the PNG; parents are created.
        title: figure title.
        group: a key (``'round'``) whose values get a line each.

    Returns:
        ``path``.
    """
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    groups: dict[Any, list[dict[str, Any]]] = {}
    for r in rows:
        groups.setdefault(r.get(group) if group else None, []).append(r)
    fig, (ax_l, ax_a) = plt.subplots(1, 2, figsize=(10, 4), dpi=110)
    for g, rs in groups.items():
        ep = [r['epoch'] for r in rs]
        tag = '' if g is None else f' {group} {g}'
        ax_l.plot(ep, [r['loss'] for r in rs], label='loss' + tag)
        for key, style in (('train_acc', '-'), ('val_acc', '--'), ('test_acc', ':')):
            if any(r.get(key) is not None for r in rs):
                ax_a.plot(ep, [100 * r[key] if r.get(key) is not None else float('nan')
                               for r in rs], style, label=key.replace('_acc', '') + tag)
    ax_l.set_xlabel('epoch')
    ax_l.set_ylabel('training loss')
    ax_a.set_xlabel('epoch')
    ax_a.set_ylabel('accuracy [%]')
    ax_a.set_ylim(0, 100)
    for ax in (ax_l, ax_a):
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    if title:
        fig.suptitle(title)
    return save_figure(fig, path)


def save_figure(fig: Any, path: str | os.PathLike) -> Path:
    """Write a matplotlib figure as PNG (parents created) and release it."""
    import matplotlib.pyplot as plt
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)
    return path
