r"""Synaptic operations and compute energy from measured spike rates (paper Sec. "Energy
Efficiency").

For each synaptic layer ``l`` (a :class:`~lsn_ros.snn.base.SynLayer` from
``model.synops_layers()``) with M neurons, C synaptic connections per neuron and the mean
spike rate F of its presynaptic spikes:

.. math::
    F_1^{(l)} = \frac{1}{T}\sum_t \frac{\#\text{spikes at } t}{\#\text{neurons}},\quad
    F_2^{(l)} = \frac{1}{N}\sum_n \frac{\#\text{spikes at } n}{\#\text{neurons}},

    OP_{Hybrid} = \sum_l M^{(l)} C^{(l)} F_1^{(l)} T + \sum_{l'} M^{(l')} C^{(l')}
    F_2^{(l')} N,

and the ANN with the same structure does ``M·C`` MACs per step (``Σ M·C·steps`` in all).
Energy (45 nm CMOS, 32-bit float, Horowitz 2014): an accumulate (AC, one SynOp) costs
0.9 pJ, a multiply-accumulate (MAC) 4.6 pJ, i.e. 5.1×.
"""
from __future__ import annotations

from typing import Any

import torch
from torch import Tensor

from .base import SynLayer, TactileModel

E_AC_PJ = 0.9
E_MAC_PJ = 4.6


def mean_rate(z: Tensor) -> float:
    """Mean spike rate of a 0/1 spike tensor (F1 for ``(T, N, ...)``, F2 for
    ``(L, N, ...)``: both are the mean over steps of spikes per neuron, and over the batch).
    """
    return float(z.detach().float().mean())


def layer_row(layer: SynLayer, rate: float) -> dict[str, Any]:
    """One table row: SynOps, ANN ops, energies (pJ) and the ANN / SNN energy ratio."""
    ann_ops = layer.m * layer.c * layer.steps
    if layer.spiking:
        synops = ann_ops * rate
        energy = synops * E_AC_PJ
    else:  # real-valued input: every connection is a MAC
        synops = float('nan')
        energy = ann_ops * E_MAC_PJ
    ann_energy = ann_ops * E_MAC_PJ
    return {
        'layer': layer.name, 'axis': layer.axis,
        'rate': 'F1' if layer.axis == 'time' else 'F2',
        'M': layer.m, 'C': layer.c, 'steps': layer.steps,
        'F': rate if layer.spiking else float('nan'),
        'synops': synops, 'ann_ops': float(ann_ops),
        'energy_pJ': energy, 'ann_energy_pJ': ann_energy,
        'ratio': ann_energy / energy if energy > 0 else float('inf'),
    }


@torch.no_grad()
def synops_table(model: TactileModel, x: Tensor) -> list[dict[str, Any]]:
    """SynOps / energy per layer and in total, per sample, from the spikes of ``x``.

    Args:
        model: a model implementing ``synops_layers()``.
        x: ``(N, L, C, T)`` input; rates are averaged over the batch.

    Returns:
        one dict per layer (keys ``layer, axis, rate, M, C, steps, F, synops, ann_ops,
        energy_pJ, ann_energy_pJ, ratio``), then one per branch prefix (``'<branch>
        total'``) when there are several, then ``'total'``.
    """
    was_training = model.training
    model.eval()
    try:
        out = model(x)
    finally:
        model.train(was_training)
    rows = []
    for layer in model.synops_layers():
        if layer.input == 'input':
            z = x
        elif layer.input in out.spikes:
            z = out.spikes[layer.input]
        else:
            raise KeyError(f'{model.name}: layer {layer.name!r} reads spikes '
                           f'{layer.input!r}, not in ModelOutput.spikes '
                           f'({", ".join(out.spikes)})')
        rows.append(layer_row(layer, mean_rate(z) if layer.spiking else float('nan')))

    def total(name: str, sel: list[dict[str, Any]]) -> dict[str, Any]:
        snn_e = sum(r['energy_pJ'] for r in sel)
        ann_e = sum(r['ann_energy_pJ'] for r in sel)
        syn = [r['synops'] for r in sel if r['synops'] == r['synops']]
        return {'layer': name, 'axis': '', 'rate': '', 'M': sum(r['M'] for r in sel),
                'C': float('nan'), 'steps': 0, 'F': float('nan'),
                'synops': float(sum(syn)), 'ann_ops': sum(r['ann_ops'] for r in sel),
                'energy_pJ': snn_e, 'ann_energy_pJ': ann_e,
                'ratio': ann_e / snn_e if snn_e > 0 else float('inf')}

    prefixes = list(dict.fromkeys(r['layer'].split('.')[0] for r in rows))
    layer_rows = list(rows)
    if len(prefixes) > 1:
        for p in prefixes:
            rows.append(total(f'{p} total', [r for r in layer_rows
                                             if r['layer'].split('.')[0] == p]))
    rows.append(total('total', layer_rows))
    return rows


def format_table(rows: list[dict[str, Any]]) -> str:
    """A plain-text table of :func:`synops_table` rows."""
    head = f'{"layer":<18} {"rate":>4} {"F":>8} {"SynOps":>12} {"ANN ops":>12} ' \
           f'{"E_snn uJ":>10} {"E_ann uJ":>10} {"ratio":>8}'
    lines = [head, '-' * len(head)]
    for r in rows:
        lines.append(f'{r["layer"]:<18} {r["rate"]:>4} {r["F"]:>8.4f} {r["synops"]:>12.4g} '
                     f'{r["ann_ops"]:>12.4g} {r["energy_pJ"] / 1e6:>10.4g} '
                     f'{r["ann_energy_pJ"] / 1e6:>10.4g} {r["ratio"]:>8.2f}')
    return '\n'.join(lines)
