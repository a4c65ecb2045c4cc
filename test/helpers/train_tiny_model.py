"""A tiny TactileModel for the training tests (import it as a --plugin in subprocesses).

Two branches like the hybrids: ``rate`` (linear readout of spike rates so far) and
``late`` (linear readout of the last quarter of the window), fused by mean; a
time-weighted running output (eq. 21 style) so evaluation sees every decision kind.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
from torch import nn

from lsn_ros.snn.base import ModelOutput, TactileModel
from lsn_ros.snn.registry import _REGISTRY, register


class TinyRate(TactileModel):
    """The tiny two-branch model of this module's docstring; input ``x (N, L, C, T)``."""

    TRAIN_DEFAULTS = {'optimizer': 'adam', 'amsgrad': True, 'lr': 0.05, 'weight_decay': 0.0,
                      'batch_size': 8, 'epochs': 6, 'lr_step': 3, 'lr_gamma': 0.5}

    def __init__(self, *, n_locations, n_channels, n_steps, n_classes, hidden=8,
                 dropout=0.1):
        super().__init__(n_locations=n_locations, n_channels=n_channels, n_steps=n_steps,
                         n_classes=n_classes, hidden=hidden, dropout=dropout)
        self.a = nn.Sequential(nn.Linear(n_locations * n_channels, hidden), nn.Tanh(),
                               nn.Dropout(dropout), nn.Linear(hidden, n_classes))
        self.b = nn.Linear(n_locations * n_channels, n_classes)

    def forward(self, x):
        self.check_input(x)
        n = x.shape[0]
        rate = x.mean(-1).reshape(n, -1)
        late = x[..., -max(1, x.shape[-1] // 4):].mean(-1).reshape(n, -1)
        o1, o2 = self.a(rate), self.b(late)
        return ModelOutput(scores=(o1 + o2) / 2, branches={'rate': o1, 'late': o2},
                           spikes={'input': x})

    def loss(self, out, y):
        return nn.functional.cross_entropy(out.scores, y)

    def running_output(self, out, t):
        w = t / (2 * self.n_steps)
        return ModelOutput(scores=(1 - w) * out.branches['rate'] + w * out.branches['late'],
                           branches=out.branches)


if 'test_tiny' not in _REGISTRY:
    register('test_tiny')(TinyRate)
else:
    TinyRate = _REGISTRY['test_tiny']  # noqa: F811 - re-import under another module name


def make_tensor_set(n_per_class=12, n_classes=3, L=6, C=2, T=10, seed=0):
    """Separable 0/1 spike data: class k fires mostly on taxels k, k+3, ..."""
    from lsn_ros.datasets import TensorSet
    g = torch.Generator().manual_seed(seed)
    xs, ys = [], []
    for k in range(n_classes):
        p = torch.full((L, C, T), 0.1)
        p[k::n_classes] = 0.6
        for _ in range(n_per_class):
            xs.append((torch.rand(L, C, T, generator=g) < p).to(torch.uint8))
            ys.append(k)
    return TensorSet(torch.stack(xs), torch.tensor(ys),
                     classes=[f'obj{k}' for k in range(n_classes)])


def write_tsg(folder: Path, ds) -> Path:
    """Write a TensorSet as a TactileSGNet release folder (sample_<i>_label_<k>.npy)."""
    folder.mkdir(parents=True)
    for i in range(len(ds)):
        np.save(folder / f'sample_{i}_label_{int(ds.y[i])}.npy',
                ds.x[i].numpy().astype(np.float32))
    return folder
