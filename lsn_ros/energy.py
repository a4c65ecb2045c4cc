"""``lsn-ros energy``: the SynOps / compute-energy table (paper Tables 4 and 6).

Measured, not assumed: the checkpoint's model runs on the given bags (binned with the
checkpoint's own binning), the mean spike rate of every layer's presynaptic spikes is
measured (F1 over time for time neurons, F2 over locations for location neurons), and
:func:`lsn_ros.snn.energy.synops_table` turns them into SynOps = M·C·F·steps per layer,
the ANN counterpart's M·C·steps MACs, and the 45 nm energies (AC 0.9 pJ, MAC 4.6 pJ).
The formulas live in ``lsn_ros/snn/energy.py``; this module is the command around them.
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import torch


def energy_table(model: Any, x: torch.Tensor, *, batch_size: int = 32) -> list[dict[str, Any]]:
    """``synops_table`` of ``model`` on ``x (N, L, C, T)``, batched (rates averaged over
    all N samples: per-batch tables are combined weighted by batch size)."""
    from .snn.energy import synops_table
    rows_acc: list[dict[str, Any]] | None = None
    n_total = 0
    model.eval()
    with torch.no_grad():
        for s in range(0, len(x), batch_size):
            xb = x[s:s + batch_size].float()
            rows = synops_table(model, xb)
            n = len(xb)
            if rows_acc is None:
                rows_acc = [{k: (v * n if _is_num(v) else v) for k, v in r.items()}
                            for r in rows]
            else:
                for acc, r in zip(rows_acc, rows):
                    for k, v in r.items():
                        if _is_num(v):
                            acc[k] += v * n
            n_total += n
    out = [{k: (v / n_total if _is_num(v) else v) for k, v in r.items()}
           for r in (rows_acc or [])]
    # ratios of averages, not averages of ratios
    for r in out:
        if r.get('energy_pJ'):
            r['ratio'] = r['ann_energy_pJ'] / r['energy_pJ']
    return out


def _json_safe(v: Any) -> Any:
    if isinstance(v, float) and (v != v or v in (float('inf'), float('-inf'))):
        return None
    return v


def _is_num(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def format_table(rows: list[dict[str, Any]]) -> str:
    """A fixed-width text table with every column the rows have."""
    if not rows:
        return '(no layers)'
    keys: list[str] = []
    for r in rows:
        keys.extend(k for k in r if k not in keys)

    def cell(v: Any) -> str:
        if isinstance(v, float):
            return f'{v:.4g}'
        return str(v)
    cells = [[cell(r.get(k, '')) for k in keys] for r in rows]
    width = [max(len(k), *(len(c[i]) for c in cells)) for i, k in enumerate(keys)]
    line = '  '.join(k.ljust(w) for k, w in zip(keys, width))
    sep = '  '.join('-' * w for w in width)
    body = ['  '.join(c.ljust(w) for c, w in zip(row, width)) for row in cells]
    return '\n'.join([line, sep, *body])


def add_arguments(p: argparse.ArgumentParser) -> None:
    from .evaluate import add_source_arguments
    add_source_arguments(p)  # the checkpoint and the bags to measure spike rates on
    p.add_argument('--max-samples', type=int, default=None, help='use at most N samples')
    p.add_argument('--batch-size', type=int, default=32, help='samples per forward pass')
    p.add_argument('--json', default=None, metavar='OUT', help='write the table here')
    p.add_argument('--cache-dir', default=None, help='binning cache folder (default: none)')


def run(args: argparse.Namespace) -> int:
    from .evaluate import open_for_cli
    opened = open_for_cli(args, 'lsn-ros energy', remap=False)
    if isinstance(opened, int):
        return opened
    ck, data = opened
    x = data.x if args.max_samples is None else data.x[:args.max_samples]
    rows = energy_table(ck.model, x, batch_size=args.batch_size)
    name = ck.meta['model_config']['name']
    print(f'{name}: SynOps / energy on {len(x)} samples (45 nm: AC 0.9 pJ, MAC 4.6 pJ)')
    try:
        from .snn.energy import format_table as snn_format
        print(snn_format(rows))
    except (ImportError, KeyError):
        print(format_table(rows))
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        safe = [{k: _json_safe(v) for k, v in r.items()} for r in rows]
        cfg = {k: v for k, v in (ck.meta['model_config'].get('kwargs') or {}).items()
               if k != 'coords'}
        Path(args.json).write_text(json.dumps({'model': name, 'checkpoint': str(args.checkpoint),
                                               'model_config': cfg,
                                               'n_samples': len(x), 'rows': safe},
                                              indent=1))
    return 0
