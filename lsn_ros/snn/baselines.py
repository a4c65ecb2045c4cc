"""ANN comparison models of the paper on the shared model API (scores = logits, CE loss).

* ``gru_mlp`` — Input–GRU–MLP, the MLP read only at the final step (VT-SNN
  ``vtsnn/models/ann.py`` ``TactMlpGru``: one GRU layer over the flattened
  (taxel, polarity) input, hidden 32, one linear layer on the last output).
* ``cnn3d`` — Input–3D CNN1–3D CNN2–FC (VT-SNN ``vtsnn/models/cnn3d.py``
  ``TactCNN3D``): per finger, the 39 taxels are arranged on VT-SNN's 9 × 7 grid (``vtsnn/cnn/
  tactile_rectangular_shape.py``: a taxel or the mean of its neighbours per cell,
  thresholded at 0.5), polarities as the 2 input channels; conv1 2→4, kernel (7, 3, 3),
  stride (4, 1, 1); conv2 4→8, kernel (5, 3, 3), stride (3, 1, 1); ReLU; the fingers'
  features concatenated into one FC. A layout that is not 39 taxels per finger is
  treated as a 1-D line of taxels (kernel (7, 3, 1)) — ``grid='line'``.
* ``logreg`` — plain multinomial logistic regression on binned spike counts: per
  (taxel, polarity) the spike count in each of ``n_windows`` equal time windows,
  ``log1p``, one linear layer, cross-entropy, trained by the epoch loop (Adam).
* ``anchor`` — the strong linear anchor: the same kind of features
  (``n_chunks`` equal time chunks, optionally ``log1p``), **standardised** with the
  training set's mean / std (buffers), one linear layer. Its weights are not trained by
  the epoch loop: :func:`lsn_ros.anchor.fit_anchor` fits them to convergence (L-BFGS,
  scikit-learn) and picks ``n_chunks`` / ``log`` / C on a validation split carved from the
  training part. As a ``TactileModel`` it checkpoints, evaluates and streams like any other.

Timestep-wise inference and streaming use the base class's literal Alg. 1 (the model on the
zero-padded window, O(T) per bin): these are comparison models, not the live ones.
"""
from __future__ import annotations

from typing import Any, ClassVar

import torch
from torch import nn, Tensor
import torch.nn.functional as F

from .base import ModelOutput, SynLayer, TactileModel
from .registry import register

__all__ = ['GRUMLP', 'CNN3D', 'LogReg', 'LinearAnchor', 'VTSNN_GRID', 'grid_matrix',
           'chunk_matrix']

#: VT-SNN's 9 × 7 arrangement of one NeuTouch pad (0-based taxel ids per cell; a cell
#: with several ids is their mean), transcribed from clear-nus/VT_SNN
#: ``vtsnn/cnn/tactile_rectangular_shape.py`` ``convert_to_rectangle``.
VTSNN_GRID: tuple[tuple[tuple[int, ...], ...], ...] = (
    ((3,), (3, 10, 6), (10,), (10, 29, 14), (24,), (24, 29, 34), (34,)),
    ((3, 1, 6), (6,), (6, 10, 11, 17, 19), (17,), (24, 28, 29, 17, 19), (29,), (29, 34, 36)),
    ((1,), (1, 6, 8, 11, 15), (11,), (19,), (28,), (22, 28, 29, 36, 32), (36,)),
    ((0, 1, 5, 8), (8,), (15,), (11, 15, 14, 20, 26, 22, 28, 19), (22,), (32,),
     (32, 33, 38, 36)),
    ((0,), (5,), (14,), (20,), (26,), (33,), (38,)),
    ((0, 2, 5, 9), (9,), (16,), (14, 16, 13, 21, 27, 23, 26, 20), (23,), (30,),
     (33, 30, 38, 37)),
    ((2,), (2, 7, 9, 13, 16), (13,), (21,), (27,), (23, 27, 31, 37, 30), (37,)),
    ((2, 7, 4), (7,), (12, 13, 7, 18, 21), (18,), (21, 18, 25, 31, 27), (31,), (31, 35, 37)),
    ((4,), (4, 7, 18), (12,), (12, 18, 25), (25,), (31, 25, 35), (35,)),
)

#: CE-trained ANNs in VT-SNN use ``torch.optim.RMSprop(net.parameters(), lr=args.lr)``
#: (``vtsnn/train_tac_ann.py``, ``vtsnn/train_cnn3d.py``); lr 1e-3 and batch 8 as for the
#: SNNs of the same repository.
ANN_TRAIN_DEFAULTS: dict[str, Any] = {
    'optimizer': 'rmsprop', 'lr': 1e-3, 'weight_decay': 0.0, 'batch_size': 8,
    'epochs': 200, 'lr_step': 0, 'lr_gamma': 1.0,
}


def grid_matrix(grid=VTSNN_GRID, n_taxels: int = 39) -> Tensor:
    """``(H·W, n_taxels)`` averaging matrix: ``cells = G @ taxels`` (row-major cells)."""
    cells = [c for row in grid for c in row]
    g = torch.zeros(len(cells), n_taxels)
    for r, ids in enumerate(cells):
        for i in ids:
            g[r, i] = 1.0 / len(ids)
    return g


class _ANNBase(TactileModel):
    """Cross-entropy on logits; ``spikes = {'input': x}`` for the energy table."""

    TRAIN_DEFAULTS: ClassVar[dict[str, Any]] = ANN_TRAIN_DEFAULTS

    def _init_sizes(self, **checks: int) -> None:
        for name, v in dict(n_locations=self.n_locations, n_channels=self.n_channels,
                            n_steps=self.n_steps, n_classes=self.n_classes, **checks).items():
            if int(v) < 1:
                raise ValueError(f'{self.name}: {name} must be >= 1, got {v}')

    def loss(self, out: ModelOutput, y: Tensor) -> Tensor:
        """Cross-entropy of the logits ``out.scores (N, K)`` against ``y (N,)``."""
        return F.cross_entropy(out.scores, y.long())


@register('gru_mlp')
class GRUMLP(_ANNBase):
    """Input–GRU–MLP (VT-SNN): GRU over time on the ``L·C`` input, linear on the final step.

    Args:
        hidden: GRU hidden size (32: VT-SNN's ``--hidden_size``; it also reproduces the
            paper's 5.89e6 GRU-MLP ops for 156 inputs × 325 steps).
    """

    def __init__(self, *, n_locations: int, n_channels: int, n_steps: int, n_classes: int,
                 hidden: int = 32):
        super().__init__(n_locations=n_locations, n_channels=n_channels, n_steps=n_steps,
                         n_classes=n_classes, hidden=hidden)
        self._init_sizes(hidden=hidden)
        self.hidden = hidden
        self.gru = nn.GRU(n_locations * n_channels, hidden, 1)
        self.fc = nn.Linear(hidden, n_classes)

    def forward(self, x: Tensor) -> ModelOutput:
        """``x (N, L, C, T)`` -> logits ``(N, K)`` from the GRU output at step T."""
        self.check_input(x)
        seq = x.reshape(x.shape[0], -1, x.shape[-1]).permute(2, 0, 1)   # (T, N, L·C)
        h, _ = self.gru(seq)
        return ModelOutput(scores=self.fc(h[-1]), spikes={'input': x})

    def synops_layers(self) -> list[SynLayer]:
        """GRU: 3 gates × H neurons × (L·C + H) MACs per step; FC once."""
        s, h = self.n_locations * self.n_channels, self.hidden
        return [SynLayer('gru', 3 * h, s + h, 'input', 'time', self.n_steps, spiking=False),
                SynLayer('fc', self.n_classes, h, 'input', 'time', 1, spiking=False)]


class _Pad3D(nn.Module):
    """VT-SNN's CNN3D feature extractor for one pad: ``(N, C, T, H, W) -> (N, F)``."""

    def __init__(self, c_in: int, spatial: tuple[int, int], n_steps: int, kernel_w: int):
        super().__init__()
        self.conv1 = nn.Conv3d(c_in, 4, kernel_size=(7, 3, kernel_w), stride=(4, 1, 1))
        self.conv2 = nn.Conv3d(4, 8, kernel_size=(5, 3, kernel_w), stride=(3, 1, 1))
        t1 = (n_steps - 7) // 4 + 1
        t2 = (t1 - 5) // 3 + 1
        h1, w1 = spatial[0] - 2, spatial[1] - (kernel_w - 1)
        h2, w2 = h1 - 2, w1 - (kernel_w - 1)
        if n_steps < 7 or t2 < 1 or h2 < 1 or w2 < 1:
            raise ValueError(f'cnn3d: T={n_steps} bins on a {spatial[0]}x{spatial[1]} grid '
                             'is too small for kernels (7,3,3)/(5,3,3) with time strides 4, 3 '
                             '(needs T >= 23 and a grid of at least 5 x 5, or 5 taxels in '
                             "'line' mode)")
        self.sizes = dict(t1=t1, t2=t2, h1=h1, w1=w1, h2=h2, w2=w2, c_in=c_in,
                          kernel_w=kernel_w)
        self.n_out = 8 * t2 * h2 * w2

    def forward(self, x: Tensor) -> Tensor:  # noqa: D102
        out = F.relu(self.conv2(F.relu(self.conv1(x))))
        return out.reshape(x.shape[0], -1)


@register('cnn3d')
class CNN3D(_ANNBase):
    """Input–3D CNN1–3D CNN2–FC (VT-SNN ``TactCNN3D``), one CNN per finger.

    Args:
        grid: ``'vtsnn'`` (VT-SNN's 9 × 7 NeuTouch grid, needs 39 taxels per finger;
            default when L is a multiple of 39) or ``'line'`` (taxels as a 1-D line).
        fingers: number of pads (default: L / 39 for ``'vtsnn'``, 1 for ``'line'``).
    """

    def __init__(self, *, n_locations: int, n_channels: int, n_steps: int, n_classes: int,
                 grid: str | None = None, fingers: int | None = None):
        if grid is None:
            grid = 'vtsnn' if n_locations % 39 == 0 else 'line'
        if grid not in ('vtsnn', 'line'):
            raise ValueError(f"cnn3d: grid must be 'vtsnn' or 'line', got {grid!r}")
        if fingers is None:
            fingers = n_locations // 39 if grid == 'vtsnn' else 1
        super().__init__(n_locations=n_locations, n_channels=n_channels, n_steps=n_steps,
                         n_classes=n_classes, grid=grid, fingers=fingers)
        self._init_sizes(fingers=fingers)
        if n_locations % fingers or (grid == 'vtsnn' and n_locations != 39 * fingers):
            raise ValueError(f"cnn3d: grid {grid!r} with {fingers} finger(s) does not fit "
                             f'L={n_locations} taxels')
        self.grid, self.fingers = grid, fingers
        self.per = n_locations // fingers
        if grid == 'vtsnn':
            self.register_buffer('g', grid_matrix(), persistent=False)
            spatial, kw = (len(VTSNN_GRID), len(VTSNN_GRID[0])), 3
        else:
            spatial, kw = (self.per, 1), 1
        self.spatial = spatial
        self.pads = nn.ModuleList(_Pad3D(n_channels, spatial, n_steps, kw)
                                  for _ in range(fingers))
        self.fc = nn.Linear(self.pads[0].n_out * fingers, n_classes)

    def images(self, x: Tensor) -> list[Tensor]:
        """Per finger, ``(N, C, T, H, W)`` images (VT-SNN grid: cell means > 0.5)."""
        n = x.shape[0]
        out = []
        for f in range(self.fingers):
            xf = x[:, f * self.per:(f + 1) * self.per]                  # (N, P, C, T)
            if self.grid == 'vtsnn':
                cells = torch.einsum('gp,npct->nctg', self.g.to(x.dtype), xf)
                img = (cells > 0.5).to(x.dtype).reshape(n, self.n_channels, self.n_steps,
                                                        *self.spatial)
            else:
                img = xf.permute(0, 2, 3, 1).unsqueeze(-1)              # (N, C, T, P, 1)
            out.append(img)
        return out

    def forward(self, x: Tensor) -> ModelOutput:
        """``x (N, L, C, T)`` -> logits ``(N, K)``."""
        self.check_input(x)
        feats = [pad(img) for pad, img in zip(self.pads, self.images(x))]
        return ModelOutput(scores=self.fc(torch.cat(feats, 1)), spikes={'input': x})

    def synops_layers(self) -> list[SynLayer]:
        """MACs of both convolutions (all fingers) and the FC, once per window."""
        s = self.pads[0].sizes
        f, kw = self.fingers, s['kernel_w']
        return [
            SynLayer('conv1', 4 * s['t1'] * s['h1'] * s['w1'] * f, s['c_in'] * 7 * 3 * kw,
                     'input', 'time', 1, spiking=False),
            SynLayer('conv2', 8 * s['t2'] * s['h2'] * s['w2'] * f, 4 * 5 * 3 * kw,
                     'input', 'time', 1, spiking=False),
            SynLayer('fc', self.n_classes, self.pads[0].n_out * f, 'input', 'time', 1,
                     spiking=False)]


@register('logreg')
class LogReg(_ANNBase):
    """Logistic regression on binned spike counts.

    Features: for every (taxel, polarity) the spike count in each of ``n_windows``
    contiguous, (near-)equal time windows, ``log1p``; one linear layer to K logits.

    Args:
        n_windows: time windows per channel (clamped to T).
    """

    TRAIN_DEFAULTS: ClassVar[dict[str, Any]] = {
        'optimizer': 'adam', 'lr': 1e-2, 'weight_decay': 1e-4, 'batch_size': 8,
        'epochs': 60, 'lr_step': 40, 'lr_gamma': 0.1,
    }

    def __init__(self, *, n_locations: int, n_channels: int, n_steps: int, n_classes: int,
                 n_windows: int = 5):
        super().__init__(n_locations=n_locations, n_channels=n_channels, n_steps=n_steps,
                         n_classes=n_classes, n_windows=n_windows)
        self._init_sizes(n_windows=n_windows)
        self.n_windows = min(int(n_windows), n_steps)
        edges = torch.linspace(0, n_steps, self.n_windows + 1).round().long()
        w = torch.zeros(n_steps, self.n_windows)
        for k in range(self.n_windows):
            w[edges[k]:edges[k + 1], k] = 1.0
        self.register_buffer('windows', w, persistent=False)               # (T, W)
        self.linear = nn.Linear(n_locations * n_channels * self.n_windows, n_classes)

    def features(self, x: Tensor) -> Tensor:
        """``(N, L·C·W)`` log1p window counts."""
        counts = x @ self.windows.to(x.dtype)                                # (N, L, C, W)
        return torch.log1p(counts).reshape(x.shape[0], -1)

    def forward(self, x: Tensor) -> ModelOutput:
        """``x (N, L, C, T)`` -> logits ``(N, K)``."""
        self.check_input(x)
        return ModelOutput(scores=self.linear(self.features(x)), spikes={'input': x})

    def synops_layers(self) -> list[SynLayer]:
        """One linear layer (the window sums are additions, not counted)."""
        return [SynLayer('linear', self.n_classes,
                         self.n_locations * self.n_channels * self.n_windows, 'input',
                         'time', 1, spiking=False)]


def chunk_matrix(n_steps: int, n_chunks: int) -> Tensor:
    """``(T, W)`` 0/1 matrix summing T bins into ``W = min(n_chunks, T)`` contiguous,
    (near-)equal chunks (edges ``round(linspace(0, T, W + 1))``)."""
    w_n = min(int(n_chunks), int(n_steps))
    edges = torch.linspace(0, n_steps, w_n + 1).round().long()
    w = torch.zeros(n_steps, w_n)
    for k in range(w_n):
        w[edges[k]:edges[k + 1], k] = 1.0
    return w


@register('anchor')
class LinearAnchor(_ANNBase):
    r"""The strong linear anchor: standardised (log-)counts per (taxel, polarity) in
    ``n_chunks`` equal time chunks -> one linear layer (multinomial logistic regression).

    .. math::
        f = \frac{g(x W_{chunks}) - \mu}{\sigma}, \qquad
        \mathrm{scores} = f A^\top + b, \qquad g = \log(1 + \cdot) \text{ or id}

    ``mu`` / ``sigma`` are persistent buffers (set by :meth:`set_standardisation`, saved in
    the checkpoint). Fitted in closed loop by :func:`lsn_ros.anchor.fit_anchor`
    (``CLOSED_FORM``: crossval and train call it instead of the epoch loop).

    Args:
        n_chunks: equal time chunks per channel (clamped to T).
        log: ``log1p`` the counts before standardising.
    """

    #: fitted by :func:`lsn_ros.anchor.fit_anchor`, not by the epoch loop
    CLOSED_FORM: ClassVar[bool] = True

    def __init__(self, *, n_locations: int, n_channels: int, n_steps: int, n_classes: int,
                 n_chunks: int = 25, log: bool = True):
        super().__init__(n_locations=n_locations, n_channels=n_channels, n_steps=n_steps,
                         n_classes=n_classes, n_chunks=int(n_chunks), log=bool(log))
        self._init_sizes(n_chunks=n_chunks)
        self.n_chunks = min(int(n_chunks), n_steps)
        self.log = bool(log)
        self.register_buffer('chunks', chunk_matrix(n_steps, self.n_chunks), persistent=False)
        d = n_locations * n_channels * self.n_chunks
        self.register_buffer('mu', torch.zeros(d))
        self.register_buffer('sigma', torch.ones(d))
        self.linear = nn.Linear(d, n_classes)

    def raw_features(self, x: Tensor) -> Tensor:
        """``x (N, L, C, T)`` -> ``(N, L·C·W)`` (log-)counts, before standardising."""
        counts = x.to(self.chunks.dtype) @ self.chunks                      # (N, L, C, W)
        f = torch.log1p(counts) if self.log else counts
        return f.reshape(x.shape[0], -1)

    def features(self, x: Tensor) -> Tensor:
        """Standardised features ``(N, L·C·W)``."""
        return (self.raw_features(x) - self.mu) / self.sigma

    @torch.no_grad()
    def set_standardisation(self, mu: Tensor, sigma: Tensor) -> None:
        """Store the training features' mean / std (``sigma`` 0 -> 1: constant features)."""
        sigma = torch.as_tensor(sigma, dtype=self.sigma.dtype).clone()
        sigma[sigma <= 0] = 1.0
        self.mu.copy_(torch.as_tensor(mu, dtype=self.mu.dtype))
        self.sigma.copy_(sigma)

    def forward(self, x: Tensor) -> ModelOutput:
        """``x (N, L, C, T)`` -> logits ``(N, K)``."""
        self.check_input(x)
        return ModelOutput(scores=self.linear(self.features(x)), spikes={'input': x})

    def synops_layers(self) -> list[SynLayer]:
        """One linear layer (chunk sums and standardising are not counted)."""
        return [SynLayer('linear', self.n_classes,
                         self.n_locations * self.n_channels * self.n_chunks, 'input',
                         'time', 1, spiking=False)]
