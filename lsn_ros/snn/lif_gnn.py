"""Hybrid_LIF_GNN (Fig. 4 of Kang et al.) and the models of its family, one implementation.

Spatial spiking GNN (TactileSGNet, TLIF over time, eq. 13)::

    x (N, L, C, T) -> per time step t: TAGConv(C -> 64, K=3) on the spatial MST G_s(t)
    -> TLIF -> FC(L·64 -> 128) -> TLIF -> FC(128 -> 256) -> TLIF -> FC(256 -> K) -> TLIF
    -> O1 (T, N, K);  O1' = mean_t O1  (eq. 15)

Temporal spiking GNN (LLIF over locations, eq. 14)::

    per location l: graph G_t(l) over T time nodes (node features = the C channels at
    that time), TAGConv(C -> 64) on the sparse (t -> t+1) or dense (i -> j, i < j)
    temporal graph -> LLIF over l -> FC(T·64 -> 128) -> LLIF -> FC(128 -> 256) -> LLIF
    -> FC(256 -> K) -> LLIF -> O2 (L, N, K);  O2' = mean_l O2  (eq. 16)

Finger layout (``finger_layout``) for multi-finger data (L = F·P taxels): ``'nodes'``
(default) makes every taxel of every finger a graph node (L nodes × C channels, one MST
per pad, LLIF over all L); ``'stacked'`` is the reference code's layout (TactileLSN
``HybridLIFGNN``: ``torch.cat((x[:, :39], x[:, 39:]), dim=-1)``): finger f's taxel p and
the others' taxel p are one node with F·C features (P nodes, one MST over a pad, LLIF over
P). The input stays ``(N, L, C, T)`` either way; the model stacks inside.

Fusion ``O' = mean(O1', O2')`` or element-wise ``max``; loss = MSE to the one-hot label
(eq. 19, mean-reduced as ``nn.MSELoss`` in the reference code); time-weighted output
``O'_tw(t) = O1'(t)(1 - t/(ζT)) + O2'(t) t/(ζT)`` (eq. 21, ζ = 2 by default).

Count readout (``count_chunks = W > 0``; off by default): a linear readout of the input's
spike counts per (taxel, channel) in W equal time chunks (the anchor's features,
:func:`lsn_ros.snn.baselines.chunk_matrix`), ``O3 = A · log(1 + counts) + b``, is added to
the fused output, ``O' = fuse(O1', O2') + O3`` (and to ``O'_tw(t)``, with the counts of
the first t bins), trained jointly by the same loss. ``A`` and ``b`` start at zero, so
training starts from the spiking model's output; the layers of the spiking branches are
initialised as without the readout.

Speed: every linear map (TAGConv, FC) is applied to all time steps (spatial branch) or
all locations (temporal branch) at once; only the element-wise membrane recurrence runs
sequentially, layer by layer (:func:`lsn_ros.snn.neurons.lif_seq`).

Registered names (one class, configured by class attributes):

=====================  ==============================================================
``hybrid_lif_gnn``     both branches, spikes (Hybrid_LIF_GNN)
``tactile_sgnet``      spatial branch alone (TactileSGNet)
``tactile_sgnet_mlp``  spatial branch with a spiking FC0 (L·C -> L·64) instead of TAGConv
``temporal_sgnn``      temporal branch alone
``recurrent_gnn``      both branches, ``activation`` linear | elu | leaky_relu instead of
                       spikes (the recurrent-GNN comparison of Table "Hybrid_LIF_GNN")
=====================  ==============================================================
"""
from __future__ import annotations

from typing import Any, ClassVar

import torch
from torch import nn, Tensor
import torch.nn.functional as F

from . import losses
from .base import ModelOutput, Streamer, SynLayer, TactileModel
from .baselines import chunk_matrix
from .graphs import (FINGER_LAYOUTS, location_order, spatial_graph, stacked_pad_coords,
                     temporal_graph)
from .neurons import (ACTIVATIONS, LIFParameters, RecurrentParameters, lif_seq, lif_step,
                      recurrent_seq, recurrent_step)
from .registry import register
from .tagconv import DenseTAGConv

#: Training recipe as published: TactileSGNet ``main.py`` and TactileLSN
#: ``train_SGNet_location_batch.py`` (Adam, amsgrad, MSE loss, lr x0.1 every 40 epochs);
#: lr 1e-3 of TactileSGNet (TactileLSN uses 1e-4 / 150 epochs for the v1 datasets),
#: batch 8 of TactileLSN. Epochs: 50, not TactileSGNet's 100. On a validation split of
#: Objects-v0 training data, Hybrid_LIF_GNN's accuracy stops rising by epoch 20-25,
#: and 50 epochs still take the one lr step at 40. The 5-round protocol then fits
#: 60 min on a 2-core CPU (docs/results.md). Pass ``--epochs 100`` for the published
#: count. Precision ``auto``: bf16 mixed precision where the CPU / GPU computes bf16
#: natively, fp32 elsewhere (``lsn_ros.recipe.choose_precision``).
LIF_GNN_TRAIN_DEFAULTS: dict[str, Any] = {
    'optimizer': 'adam', 'amsgrad': True, 'lr': 1e-3, 'weight_decay': 0.0,
    'batch_size': 8, 'epochs': 50, 'lr_step': 40, 'lr_gamma': 0.1, 'precision': 'auto',
}

_DEFAULTS: dict[str, Any] = {
    'coords': None,             # (L, 2) taxel x/y (required by the TAGConv spatial branch)
    'taxels_per_finger': None,  # pad size P (default 39 if L % 39 == 0 else L)
    'k_hops': 3,                # TAGConv hops K
    'conv_channels': 64,        # TAGConv filters
    'hidden': [128, 256],       # FC1, FC2 sizes
    'temporal_graph': 'sparse',  # 'sparse' | 'dense'
    'fusion': 'mean',           # 'mean' | 'max'
    'location_order': 'loop',   # 'arch' | 'whorl' | 'loop' | 'random' | 'random_paper' | list
    'order_seed': 0,            # seed of location_order='random'
    'zeta': 2.0,                # eq. 21
    'u_th': 0.5, 'decay': 0.2, 'surrogate_a': 0.5,  # LIF (STBP)
    'activation': 'spike',      # 'spike' | 'linear' | 'elu' | 'leaky_relu'
    'finger_layout': 'nodes',   # 'nodes' (F·P nodes x C) | 'stacked' (P nodes x F·C)
    'count_chunks': 0,          # W > 0: add a linear readout of counts in W time chunks
}


def stack_fingers(x: Tensor, fingers: int) -> Tensor:
    """The ``'stacked'`` finger layout: ``x (N, F·P, C, ...) -> (N, P, F·C, ...)``.

    Channel ``f·C + c`` of node ``p`` is channel ``c`` of finger ``f``'s taxel ``p``, the
    reference's ``torch.cat((x[:, :P], x[:, P:]), dim=2)``. Works on windows
    ``(N, L, C, T)`` and on single bins ``(N, L, C)``; the identity for one finger.
    """
    if fingers == 1:
        return x
    return x.unflatten(1, (fingers, x.shape[1] // fingers)).transpose(1, 2).flatten(2, 3)


class LIFGNN(TactileModel):
    """The Hybrid_LIF_GNN family (see module docstring).

    Args:
        n_locations, n_channels, n_steps, n_classes: L, C, T, K.
        coords: ``(L, 2)`` list of taxel coordinates (JSON-able) for the spatial MST.
        taxels_per_finger: pad size (the MST and the location order are per pad).
        k_hops, conv_channels, hidden: layer sizes.
        temporal_graph: ``'sparse'`` or ``'dense'``.
        fusion: ``'mean'`` or ``'max'``.
        location_order: LLIF visiting order (see :func:`lsn_ros.snn.graphs.location_order`).
        order_seed: seed for ``'random'``.
        zeta: ζ of the time-weighted output (eq. 21).
        u_th, decay, surrogate_a: LIF parameters (eqs. 13, 14; STBP surrogate width).
        activation: ``'spike'`` or, for the recurrent GNN, an activation name.
        finger_layout: ``'nodes'`` (L nodes × C features) or ``'stacked'`` (P nodes ×
            F·C features, the reference code's two-finger layout; needs congruent pads).
        count_chunks: W > 0 adds the count readout (module docstring) over W time
            chunks (clamped to T); 0 (default): none.
    """

    BRANCHES: ClassVar[tuple[str, ...]] = ('spatial', 'temporal')
    SPATIAL_INPUT: ClassVar[str] = 'tagconv'
    SPIKING: ClassVar[bool] = True
    TRAIN_DEFAULTS = LIF_GNN_TRAIN_DEFAULTS
    #: one sample's layer tensors hold ~2.5 M values (T·L·64 per conv layer), so beyond 8
    #: samples a forward pass streams through memory instead of cache (the results do
    #: not depend on the batch size)
    EVAL_BATCH_SIZE = 8
    #: training-time options set by the recipe (lsn_ros.train.fit: ``dropout``,
    #: ``label_smoothing``); not part of the config: they do not change the eval model
    hidden_dropout: float = 0.0
    label_smoothing: float = 0.0
    #: ``'window'`` (eq. 19 on O') or ``'steps'`` (eq. 19 at every time step, :meth:`loss`)
    step_loss: str = 'window'
    #: the values of the recipe's training options this model takes (recipe.TRAIN_OPTIONS)
    TRAIN_OPTION_VALUES: ClassVar[dict[str, tuple[str, ...]]] = {
        'step_loss': ('window', 'steps')}

    def __init__(self, *, n_locations: int, n_channels: int, n_steps: int, n_classes: int,
                 **hparams: Any):
        unknown = sorted(set(hparams) - set(_DEFAULTS))
        if unknown:
            raise TypeError(f'{self.name}: unknown hyper-parameter(s) {unknown}; known: '
                            f'{sorted(_DEFAULTS)}')
        hp = {**_DEFAULTS, **hparams}
        if not self.SPIKING and hp['activation'] == 'spike':
            hp['activation'] = 'linear'
        hp['hidden'] = [int(h) for h in hp['hidden']]
        if hp['coords'] is not None:
            hp['coords'] = [[float(a), float(b)] for a, b in torch.as_tensor(
                hp['coords'], dtype=torch.float64).tolist()]
        super().__init__(n_locations=n_locations, n_channels=n_channels, n_steps=n_steps,
                         n_classes=n_classes, **hp)
        self._validate(hp)
        self.hp = hp
        T, K = n_steps, n_classes
        # graph nodes / node features (the finger layout): L, C or P, F·C
        per = hp['taxels_per_finger'] or (39 if n_locations % 39 == 0 else n_locations)
        self.n_fingers = n_locations // per if hp['finger_layout'] == 'stacked' else 1
        L, C = n_locations // self.n_fingers, n_channels * self.n_fingers
        self.graph_nodes, self.graph_channels = L, C
        Fc, (H1, H2) = int(hp['conv_channels']), hp['hidden']
        self.lif = LIFParameters(float(hp['u_th']), float(hp['decay']),
                                 float(hp['surrogate_a']))
        self.rec = RecurrentParameters(float(hp['decay']), hp['activation'])
        self.spiking = hp['activation'] == 'spike'
        order = location_order(hp['location_order'], L,
                               per if self.n_fingers > 1 else hp['taxels_per_finger'],
                               int(hp['order_seed']))
        self.register_buffer('order', torch.tensor(order, dtype=torch.long), persistent=False)
        if 'spatial' in self.BRANCHES:
            if self.SPATIAL_INPUT == 'tagconv':
                if hp['coords'] is None:
                    raise ValueError(
                        f'{self.name}: the spatial TAGConv branch needs coords, the (L, 2) '
                        'taxel coordinates, e.g. coords=layout.coords.tolist(), '
                        'taxels_per_finger=layout.taxels_per_finger')
                if self.n_fingers > 1:  # one MST over a pad (all pads congruent)
                    ei = spatial_graph(stacked_pad_coords(hp['coords'], per))
                else:
                    ei = spatial_graph(hp['coords'], hp['taxels_per_finger'])
                self.s_conv = DenseTAGConv(C, Fc, ei, L, k=int(hp['k_hops']))
            else:
                self.s_fc0 = nn.Linear(L * C, L * Fc)
            self.s_fc1 = nn.Linear(L * Fc, H1)
            self.s_fc2 = nn.Linear(H1, H2)
            self.s_fc3 = nn.Linear(H2, K)
        if 'temporal' in self.BRANCHES:
            ei = temporal_graph(T, hp['temporal_graph'])
            self.t_conv = DenseTAGConv(C, Fc, ei, T, k=int(hp['k_hops']))
            self.t_fc1 = nn.Linear(T * Fc, H1)
            self.t_fc2 = nn.Linear(H1, H2)
            self.t_fc3 = nn.Linear(H2, K)
        if int(hp['count_chunks']) > 0:  # built last: the layers above draw the same init
            self._init_counts(min(int(hp['count_chunks']), T))

    def _init_counts(self, W: int) -> None:
        """The count readout over ``W`` chunks: ``c_chunks (T, W)``, ``c_fc`` zero."""
        self.register_buffer('c_chunks', chunk_matrix(self.n_steps, W), persistent=False)
        self.c_fc = nn.Linear(self.n_locations * self.n_channels * W, self.n_classes)
        nn.init.zeros_(self.c_fc.weight)
        nn.init.zeros_(self.c_fc.bias)

    def _validate(self, hp: dict[str, Any]) -> None:
        L = self.n_locations
        if hp['fusion'] not in ('mean', 'max'):
            raise ValueError(f"fusion must be 'mean' or 'max', got {hp['fusion']!r}")
        if hp['temporal_graph'] not in ('sparse', 'dense'):
            raise ValueError("temporal_graph must be 'sparse' or 'dense', got "
                             f"{hp['temporal_graph']!r}")
        if hp['activation'] != 'spike' and hp['activation'] not in ACTIVATIONS:
            raise ValueError(f"activation must be 'spike' or one of {list(ACTIVATIONS)}, "
                             f"got {hp['activation']!r}")
        if self.SPIKING != (hp['activation'] == 'spike'):
            raise ValueError(f'{self.name}: activation {hp["activation"]!r} does not fit '
                             f'this model (use recurrent_gnn for non-spiking units)')
        if hp['coords'] is not None and len(hp['coords']) != L:
            raise ValueError(f'coords has {len(hp["coords"])} rows, expected L={L}')
        if float(hp['zeta']) <= 0:
            raise ValueError(f"zeta must be > 0, got {hp['zeta']}")
        if len(hp['hidden']) != 2:
            raise ValueError(f"hidden must be [FC1, FC2], got {hp['hidden']}")
        if int(hp['count_chunks']) < 0 or int(hp['count_chunks']) != hp['count_chunks']:
            raise ValueError(f"count_chunks must be an integer >= 0, got {hp['count_chunks']}")
        if hp['finger_layout'] not in FINGER_LAYOUTS:
            raise ValueError(f'finger_layout must be one of {list(FINGER_LAYOUTS)}, got '
                             f"{hp['finger_layout']!r}")
        per = hp['taxels_per_finger']
        if hp['finger_layout'] == 'stacked' and per and L % int(per):
            raise ValueError(f'finger_layout=stacked: L={L} is not a multiple of '
                             f'taxels_per_finger={per}')

    # ------------------------------------------------------------------ neurons
    def act_seq(self, i: Tensor, order: Tensor | None = None, hidden: bool = False
                ) -> Tensor:
        """Neuron layer over dim 0 (time for TLIF, location in ``order`` for LLIF).

        ``hidden``: the spikes feed another FC layer, so under bf16 autocast they are
        returned in bf16 (the 0 / 1 the matmul would cast them to); the output layer's
        spikes stay float32 (their means are the scores)."""
        if self.spiking:
            zdt = torch.bfloat16 if hidden and i.dtype == torch.bfloat16 else None
            return lif_seq(i, self.lif, order=order, spikes_dtype=zdt)[0]
        return recurrent_seq(i, self.rec, order=order)

    def act_step(self, i: Tensor, state: Any) -> tuple[Tensor, Any]:
        """One neuron step (single-step mode of :meth:`act_seq` with ``dim=0``)."""
        if self.spiking:
            return lif_step(i, state, self.lif)
        return recurrent_step(i, state, self.rec)

    # ------------------------------------------------------------------ branches
    def graph_input(self, x: Tensor) -> Tensor:
        """The input in the graph layout: ``(N, L, C, ...) -> (N, L_g, C_g, ...)``, the
        identity for ``finger_layout='nodes'``, :func:`stack_fingers` for ``'stacked'``
        (``L_g = P``, ``C_g = F·C``)."""
        return stack_fingers(x, self.n_fingers)

    def spatial_input(self, x_t: Tensor) -> Tensor:
        """First-layer current of the spatial branch, ``x_t (..., L_g, C_g) -> (..., L_g·64)``
        (graph layout, :meth:`graph_input`)."""
        if self.SPATIAL_INPUT == 'tagconv':
            return self.s_conv(x_t).flatten(-2)
        return self.s_fc0(x_t.flatten(-2))

    def spatial_branch(self, x: Tensor) -> tuple[Tensor, dict[str, Tensor]]:
        """``x (N, L_g, C_g, T)`` (graph layout) -> ``O1 (T, N, K)`` and the layer spikes
        (each ``(T, N, F)``)."""
        xt = x.permute(3, 0, 1, 2)  # (T, N, L, C): all steps through one linear map
        z0 = self.act_seq(self.spatial_input(xt), hidden=True)
        z1 = self.act_seq(self.s_fc1(self._drop(z0)), hidden=True)
        z2 = self.act_seq(self.s_fc2(self._drop(z1)), hidden=True)
        z3 = self.act_seq(self.s_fc3(self._drop(z2)))
        first = 'spatial.conv' if self.SPATIAL_INPUT == 'tagconv' else 'spatial.fc0'
        return z3, {first: z0, 'spatial.fc1': z1, 'spatial.fc2': z2, 'spatial.fc3': z3}

    def temporal_branch(self, x: Tensor) -> tuple[Tensor, dict[str, Tensor]]:
        """``x (N, L_g, C_g, T)`` (graph layout) -> ``O2 (L_g, N, K)`` and layer spikes
        (``(L_g, N, T, 64)``, then ``(L_g, N, F)``), LLIF over L_g in the location order."""
        xl = x.permute(1, 0, 3, 2)  # (L, N, T, C): L temporal graphs, all at once
        z0 = self.act_seq(self.t_conv(xl), self.order, hidden=True)
        z1 = self.act_seq(self.t_fc1(self._drop(z0.flatten(2))), self.order, hidden=True)
        z2 = self.act_seq(self.t_fc2(self._drop(z1)), self.order, hidden=True)
        z3 = self.act_seq(self.t_fc3(self._drop(z2)), self.order)
        return z3, {'temporal.conv': z0, 'temporal.fc1': z1, 'temporal.fc2': z2,
                    'temporal.fc3': z3}

    @property
    def has_counts(self) -> bool:
        """Whether the count readout is on (``count_chunks > 0``)."""
        return hasattr(self, 'c_fc')

    def count_readout(self, counts: Tensor) -> Tensor:
        """``O3 = A · log(1 + counts) + b``: ``counts (N, L, C, W)`` spike counts per time
        chunk (of the bins seen so far) -> ``(N, K)``."""
        return self.c_fc(torch.log1p(counts.to(self.c_fc.weight.dtype)).flatten(1))

    def chunk_counts(self, x: Tensor) -> Tensor:
        """``x (N, L, C, T)`` -> ``(N, L, C, W)`` spike counts per time chunk."""
        return x.to(self.c_chunks.dtype) @ self.c_chunks

    def _drop(self, z: Tensor) -> Tensor:
        """Dropout on hidden spikes (training only; ``hidden_dropout`` p, inverted
        scaling); the identity in eval mode and at p = 0."""
        if self.training and self.hidden_dropout > 0:
            return F.dropout(z, self.hidden_dropout, training=True)
        return z

    def fuse(self, branches: dict[str, Tensor]) -> Tensor:
        """``O'`` = mean or element-wise max of the branch label vectors ``(N, K)``, plus
        the count readout ``branches['counts']`` when the model has one."""
        vals = [branches[b] for b in self.BRANCHES]
        if len(vals) == 1:
            out = vals[0]
        elif self.hp['fusion'] == 'max':
            out = torch.maximum(vals[0], vals[1])
        else:
            out = (vals[0] + vals[1]) / 2
        return out + branches['counts'] if 'counts' in branches else out

    def forward(self, x: Tensor) -> ModelOutput:
        """``x (N, L, C, T)`` -> :class:`ModelOutput` with ``scores (N, K)`` = O',
        ``branches`` O1' / O2' (eqs. 15, 16), ``extra['o1'] (T, N, K)`` /
        ``extra['o2'] (L_g, N, K)`` the output spike trains (``L_g`` = L, or P for the
        stacked finger layout), ``spikes`` per layer; with the count readout
        ``branches['counts']`` is O3 and ``scores`` = O' + O3."""
        self.check_input(x)
        x_in, x = x, self.graph_input(x)
        branches: dict[str, Tensor] = {}
        spikes: dict[str, Tensor] = {}
        extra: dict[str, Tensor] = {}
        if 'spatial' in self.BRANCHES:
            o1, sp = self.spatial_branch(x)
            branches['spatial'] = o1.mean(0)  # eq. 15
            spikes.update(sp)
            extra['o1'] = o1
        if 'temporal' in self.BRANCHES:
            o2, sp = self.temporal_branch(x)
            branches['temporal'] = o2.mean(0)  # eq. 16
            spikes.update(sp)
            extra['o2'] = o2
        if self.has_counts:
            branches['counts'] = self.count_readout(self.chunk_counts(x_in))
        return ModelOutput(self.fuse(branches), branches, spikes, extra)

    def loss(self, out: ModelOutput, y: Tensor) -> Tensor:
        """Eq. 19: MSE between O' and the one-hot label (``nn.MSELoss``, mean); with
        ``label_smoothing`` ε the targets are ``(1 - ε)·one_hot + ε/K``.

        With ``step_loss = 'steps'`` (temporal efficient training, Deng et al., ICLR 2022:
        the loss of every step's output, averaged, instead of the loss of the averaged
        output) eq. 19 is taken at every time step t of the spatial branch,
        ``fuse(o1[t], O2')`` (plus O3), and averaged over t: for mean fusion it equals
        eq. 19 plus ``mean_t ||o1[t] - O1'||² / (4K)``, a penalty on the spatial output's
        variation over time. The temporal branch runs over locations and keeps O2'.

        Raises:
            ValueError: ``'steps'`` on a model without a spatial branch.
        """
        if self.step_loss == 'window':
            return losses.mse_one_hot_loss(out.scores, y, smoothing=self.label_smoothing)
        if self.step_loss != 'steps' or 'o1' not in out.extra:
            raise ValueError(f"{self.name}: step_loss must be 'window', or 'steps' on a "
                             f'model with a spatial branch, got {self.step_loss!r}')
        o1 = out.extra['o1']                                          # (T, N, K)
        per_step = self.fuse({**out.branches, 'spatial': o1})         # (T, N, K)
        return losses.mse_one_hot_loss(per_step.flatten(0, 1), y.repeat(o1.shape[0]),
                                       smoothing=self.label_smoothing)

    # ------------------------------------------------------------------ timestep-wise
    def _decision(self, branches: dict[str, Tensor], t: int) -> ModelOutput:
        hybrid = self.fuse(branches)
        named = {**branches, 'hybrid': hybrid}
        scores = hybrid
        if len(self.BRANCHES) == 2:  # eq. 21
            w = t / (float(self.hp['zeta']) * self.n_steps)
            scores = branches['spatial'] * (1 - w) + branches['temporal'] * w
            if 'counts' in branches:
                scores = scores + branches['counts']
            named['time_weighted'] = scores
        return ModelOutput(scores, named)

    def running_output(self, out: ModelOutput, t: int) -> ModelOutput:
        """Alg. 2 at time ``t`` given the output on the zero-padded window: O1'(t) is the
        mean of the first ``t`` spatial outputs, O2'(t) the temporal branch on the padded
        input; ``scores`` = the time-weighted O'_tw(t) (eq. 21) for the hybrid (equal to
        the mean fusion at t = T for ζ = 2), the branch itself for one-branch models.
        ``branches`` holds 'spatial', 'temporal', 'hybrid' (and 'time_weighted')."""
        br = {}
        if 'spatial' in self.BRANCHES:
            br['spatial'] = out.extra['o1'][:t].mean(0)
        if 'temporal' in self.BRANCHES:
            br['temporal'] = out.branches['temporal']
        if self.has_counts:
            br['counts'] = out.branches['counts']
        return self._decision(br, t)

    @torch.no_grad()
    def timestep_scores(self, x: Tensor, method: str = 'stream') -> dict[str, Tensor]:
        """Timestep-wise inference (Alg. 2).

        Args:
            x: ``(N, L, C, T)``.
            method: ``'stream'`` (default): the incremental :class:`LIFGNNStreamer`, batched
                over N (O(T) in all); ``'recompute'``: Alg. 2 literally, the spatial branch
                once (causal: its step i sees bins <= i) and the temporal branch on every
                zero-padded window (O(T²)). Tested equal.

        Returns:
            name -> ``(T, N, K)`` for 'spatial', 'temporal', 'hybrid' and, for the hybrid,
            'time_weighted' (eq. 21).
        """
        self.check_input(x)
        if method == 'stream':
            st = self.streamer(x.shape[0])
            res_s: dict[str, list[Tensor]] = {}
            for t in range(self.n_steps):
                for k, v in st.step(x[..., t]).branches.items():
                    res_s.setdefault(k, []).append(v)
            return {k: torch.stack(v) for k, v in res_s.items()}
        if method != 'recompute':
            raise ValueError(f"method must be 'stream' or 'recompute', got {method!r}")
        x_orig, x = x, self.graph_input(x)
        T, n = self.n_steps, x.shape[0]
        chunk = max(1, 16 // n)  # zero-padded windows batched together
        cols: dict[str, list[Tensor]] = {}
        if 'spatial' in self.BRANCHES:
            o1, _ = self.spatial_branch(x)
            steps = torch.arange(1, T + 1, dtype=o1.dtype, device=o1.device)
            cols['spatial'] = list(o1.cumsum(0) / steps[:, None, None])
        if 'temporal' in self.BRANCHES:
            rows = []
            for t0 in range(1, T + 1, chunk):
                ts = range(t0, min(T, t0 + chunk - 1) + 1)
                xs = []
                for t in ts:
                    xt = torch.zeros_like(x)
                    xt[..., :t] = x[..., :t]
                    xs.append(xt)
                o2, _ = self.temporal_branch(torch.cat(xs))
                rows += list(o2.mean(0).split(n))
            cols['temporal'] = rows
        names = list(self.BRANCHES)
        if self.has_counts:  # the counts of the first t bins: a cumulative sum over time
            per_bin = x_orig.to(self.c_chunks.dtype)[..., None] * self.c_chunks  # N,L,C,T,W
            cum = per_bin.cumsum(3).permute(3, 0, 1, 2, 4)                      # T,N,L,C,W
            cols['counts'] = [self.count_readout(c) for c in cum]
            names.append('counts')
        res: dict[str, list[Tensor]] = {}
        for t in range(1, T + 1):
            d = self._decision({b: cols[b][t - 1] for b in names}, t)
            for k, v in d.branches.items():
                res.setdefault(k, []).append(v)
        return {k: torch.stack(v) for k, v in res.items()}

    def streamer(self, batch_size: int = 1) -> 'LIFGNNStreamer':
        """Incremental bin-by-bin streamer (see :class:`LIFGNNStreamer`)."""
        return LIFGNNStreamer(self, batch_size)

    # ------------------------------------------------------------------ SynOps
    def synops_layers(self) -> list[SynLayer]:
        """Synaptic layers (see :class:`~lsn_ros.snn.base.SynLayer`). A TAGConv neuron
        integrates ``C_in · mean_u Σ_k nnz(Â^k[u, :])`` inputs (its K-hop receptive field)."""
        L, C, T, K = self.graph_nodes, self.graph_channels, self.n_steps, self.n_classes
        Fc, (H1, H2) = int(self.hp['conv_channels']), self.hp['hidden']
        sp = self.spiking
        out: list[SynLayer] = []

        def conv_c(conv: DenseTAGConv) -> float:
            return C * float((conv.hops != 0).sum()) / conv.n_nodes

        if 'spatial' in self.BRANCHES:
            if self.SPATIAL_INPUT == 'tagconv':
                out.append(SynLayer('spatial.conv', L * Fc, conv_c(self.s_conv), 'input',
                                    'time', T))
                first = 'spatial.conv'
            else:
                out.append(SynLayer('spatial.fc0', L * Fc, L * C, 'input', 'time', T))
                first = 'spatial.fc0'
            out += [SynLayer('spatial.fc1', H1, L * Fc, first, 'time', T, sp),
                    SynLayer('spatial.fc2', H2, H1, 'spatial.fc1', 'time', T, sp),
                    SynLayer('spatial.fc3', K, H2, 'spatial.fc2', 'time', T, sp)]
        if 'temporal' in self.BRANCHES:
            out += [SynLayer('temporal.conv', T * Fc, conv_c(self.t_conv), 'input',
                             'location', L),
                    SynLayer('temporal.fc1', H1, T * Fc, 'temporal.conv', 'location', L, sp),
                    SynLayer('temporal.fc2', H2, H1, 'temporal.fc1', 'location', L, sp),
                    SynLayer('temporal.fc3', K, H2, 'temporal.fc2', 'location', L, sp)]
        if self.has_counts:  # real-valued (log-count) inputs: MACs, once per window
            out.append(SynLayer('counts.fc', K, self.c_fc.in_features, 'input', 'time', 1,
                                spiking=False))
        return out


class LIFGNNStreamer(Streamer):
    """Incremental Alg. 2: per-bin cost does not grow with T (sparse temporal graph).

    * Spatial branch: one TLIF step per layer on the new bin (O(1) per bin).
    * Temporal branch: a new bin ``t`` changes the hop features ``Â^k X`` only at the
      nodes ``j`` with ``Â^k[j, t] != 0`` (``t..t+K`` for the sparse graph; every later
      node for the dense graph), so only those TAGConv outputs and their LLIF spikes are
      recomputed; the FC1 pre-activation of every location is updated by the change of
      those spikes (``W1[:, j] · Δz0[j]``); the three LLIF scans over L on FC1..FC3 run
      again (their cost depends on L, not T) - lazily: :meth:`update` feeds a bin,
      :meth:`output` runs the scans when a decision is asked for (:meth:`step` = both).

    Equal to :meth:`LIFGNN.timestep_scores` at every t (tested in float64).
    """

    def __init__(self, model: LIFGNN, batch_size: int = 1):
        self.model = model
        self.batch_size = batch_size
        self.reset()

    @torch.no_grad()
    def reset(self) -> None:
        """Start a new window (no bins seen)."""
        m = self.model
        p = next(m.parameters())
        dev, dt = p.device, p.dtype
        n, L, C, T = self.batch_size, m.graph_nodes, m.graph_channels, m.n_steps
        self.t = 0
        if 'spatial' in m.BRANCHES:
            self._sstate: list[Any] = [None] * 4
            self._o1_sum = torch.zeros(n, m.n_classes, device=dev, dtype=dt)
        if 'temporal' in m.BRANCHES:
            conv = m.t_conv
            kk = conv.k + 1
            self._hops = conv.hops.to(dev, dt)  # (K+1, T, T) [hop, target, source]
            support = (self._hops != 0).any(0)  # [target j, source t]
            support[torch.arange(T), torch.arange(T)] = True
            self._cols = [support[:, t].nonzero().flatten() for t in range(T)]
            self._h = torch.zeros(L, n, T, kk, C, device=dev, dtype=dt)
            j0 = conv.lin(self._h.flatten(-2))  # the all-zero window: bias only
            self._z0 = m.act_seq(j0, m.order)  # (L, N, T, F)
            fc1 = m.t_fc1
            # FC1 weight as (H1, T, F); pre-activation kept in float64 (exact updates)
            self._w1 = fc1.weight.view(fc1.out_features, T, -1)
            self._p1 = fc1(self._z0.flatten(2)).double()  # (L, N, H1)
        if m.has_counts:
            self._counts = torch.zeros(n, m.n_locations, m.n_channels, m.c_chunks.shape[1],
                                       device=dev, dtype=dt)
            self._chunk_of = m.c_chunks.argmax(1).tolist()  # bin t -> its chunk
        self._out: ModelOutput | None = None

    def _temporal_tail(self) -> Tensor:
        m = self.model
        z1 = m.act_seq(self._p1.to(self._z0.dtype), m.order)
        z2 = m.act_seq(m.t_fc2(z1), m.order)
        z3 = m.act_seq(m.t_fc3(z2), m.order)
        return z3.mean(0)  # eq. 16

    @torch.no_grad()
    def update(self, frame: Tensor) -> None:
        """Feed one bin ``frame (N, L, C)``; update the state only (spatial branch step,
        temporal hop features, LLIF spikes of the touched nodes, FC1 pre-activation); the
        three LLIF scans over L run in :meth:`output`.

        Raises:
            ValueError: wrong frame shape, or more than T bins without :meth:`reset`.
        """
        m = self.model
        want = (self.batch_size, m.n_locations, m.n_channels)
        if tuple(frame.shape) != want:
            raise ValueError(f'{m.name} streamer: expected a bin of shape (N, L, C) = '
                             f'{want}, got {tuple(frame.shape)}')
        if self.t >= m.n_steps:
            raise ValueError(f'window full ({self.t} bins): call reset() for a new window')
        t = self.t
        if m.has_counts:
            self._counts[..., self._chunk_of[t]] += frame.to(self._counts.dtype)
        frame = m.graph_input(frame)  # (N, L_g, C_g)
        frame = frame.to(self._o1_sum.dtype if 'spatial' in m.BRANCHES else self._h.dtype)
        if 'spatial' in m.BRANCHES:
            st = self._sstate
            z, st[0] = m.act_step(m.spatial_input(frame), st[0])
            z, st[1] = m.act_step(m.s_fc1(z), st[1])
            z, st[2] = m.act_step(m.s_fc2(z), st[2])
            z, st[3] = m.act_step(m.s_fc3(z), st[3])
            self._o1_sum += z
        if 'temporal' in m.BRANCHES:
            s = self._cols[t]
            coef = self._hops[:, s, t].t()  # (|S|, K+1)
            xl = frame.transpose(0, 1)  # (L, N, C)
            self._h[:, :, s] += coef[None, None, :, :, None] * xl[:, :, None, None, :]
            j0 = m.t_conv.lin(self._h[:, :, s].flatten(-2))  # (L, N, |S|, F)
            z0 = m.act_seq(j0, m.order)
            dz = z0 - self._z0[:, :, s]
            self._z0[:, :, s] = z0
            self._p1 += torch.einsum('lnsf,osf->lno', dz.double(),
                                     self._w1[:, s].double())
        self.t += 1
        self._out = None

    def _compute_output(self) -> ModelOutput:
        """The decision after the bins fed so far (as :meth:`LIFGNN.running_output`);
        :meth:`Streamer.output` calls it once per bin."""
        m = self.model
        br: dict[str, Tensor] = {}
        if 'spatial' in m.BRANCHES:
            br['spatial'] = self._o1_sum / self.t
        if 'temporal' in m.BRANCHES:
            br['temporal'] = self._temporal_tail()
        if m.has_counts:
            br['counts'] = m.count_readout(self._counts)
        return m._decision(br, self.t)


@register('hybrid_lif_gnn')
class HybridLIFGNN(LIFGNN):
    """Hybrid_LIF_GNN: spatial SGNN (TLIF) ‖ temporal SGNN (LLIF), fused (Fig. 4)."""


@register('tactile_sgnet')
class TactileSGNet(LIFGNN):
    """TactileSGNet (Gu et al. 2020): the spatial spiking GNN branch alone."""

    BRANCHES = ('spatial',)


@register('tactile_sgnet_mlp')
class TactileSGNetMLP(LIFGNN):
    """TactileSGNet-MLP: spiking FC0 (L·C -> L·64) in place of the spiking TAGConv."""

    BRANCHES = ('spatial',)
    SPATIAL_INPUT = 'fc'


@register('temporal_sgnn')
class TemporalSGNN(LIFGNN):
    """The temporal spiking GNN branch (LLIF over locations) alone."""

    BRANCHES = ('temporal',)


@register('recurrent_gnn')
class RecurrentGNN(LIFGNN):
    """Recurrent GNN: the Hybrid_LIF_GNN architecture with ``activation`` (linear | elu |
    leaky_relu; default linear) in place of spikes."""

    SPIKING = False
    #: the paper gives no recipe for the GNNs; Adam at 1e-3 oscillates for the linear
    #: unit even on a fixed batch, 1e-4 (TactileLSN's rate for the v1 datasets) does not
    TRAIN_DEFAULTS = {**LIF_GNN_TRAIN_DEFAULTS, 'lr': 1e-4}
