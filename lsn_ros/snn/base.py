"""The one model API every lsn_ros model (the hybrids, their branches, every comparison
model) implements, so training, evaluation, the engine and the benchmarks treat them alike.

Canonical input layout, everywhere in lsn_ros: ``x`` of shape ``(N, L, C, T)`` = batch ×
locations (taxels; 2 fingers = 78, finger-major) × channels (polarities) × time bins, float
0/1, exactly as the NeuTouch arrays are stored. Convert only at the edges.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable, ClassVar, Iterable

import torch
from torch import nn, Tensor


@dataclass
class ModelOutput:
    """What a forward pass returns.

    Attributes:
        scores: ``(N, K)`` the decision vector; ``scores.argmax(-1)`` is the predicted class
            (rates for LIF models, spike counts for SRM models, logits for ANNs).
        branches: ``(N, K)`` decision vectors of each branch, e.g. ``{'spatial': O1',
            'temporal': O2'}`` (eqs. 15, 16) or ``{'tsrm': ..., 'lsrm': ...}``.
        spikes: layer name -> spike tensor of that layer, for measured spike rates (SynOps).
        extra: anything else a model's loss needs (e.g. raw output spike trains).
    """

    scores: Tensor
    branches: dict[str, Tensor] = field(default_factory=dict)
    spikes: dict[str, Tensor] = field(default_factory=dict)
    extra: dict[str, Tensor] = field(default_factory=dict)


@dataclass(frozen=True)
class SynLayer:
    """One synaptic layer, as :func:`lsn_ros.snn.energy.synops_table` counts it.

    SynOps of the layer = ``m * c * F * steps`` with ``F`` the measured mean rate of the
    layer's *presynaptic* spikes (eqs. F1 / F2 of the paper's energy section: ``F1`` over
    time for time neurons, ``F2`` over locations for location neurons); ANN ops of the
    same layer = ``m * c * steps`` (every connection is a MAC at every step).

    Attributes:
        name: layer name, e.g. ``'spatial.fc1'``.
        m: M, neurons of the layer at one step (time step or location).
        c: C, synaptic connections per neuron (may be fractional, e.g. graph hops).
        input: key in ``ModelOutput.spikes`` of the presynaptic spikes (0/1 tensor), or
            ``'input'`` for the model input ``x``.
        axis: ``'time'`` (T steps, rate F1) or ``'location'`` (N locations, rate F2).
        steps: how many steps the layer runs: T for ``'time'``, N (= L) for
            ``'location'``.
        spiking: False for a layer whose input is real-valued (counted as MACs).
    """

    name: str
    m: int
    c: float
    input: str
    axis: str
    steps: int
    spiking: bool = True


class Streamer:
    """Live, bin-by-bin inference with explicit state (the engine owns one per stream).

    Lazy by protocol: :meth:`update` feeds one bin and only updates state;
    :meth:`output` computes the running decision after the bins fed so far when it is
    asked for (once per bin, cached); :meth:`step` is both. A caller that decides every
    ``stride`` bins (the slip engine) pays the decision once per decision.

    This generic version keeps the bins seen so far and re-runs the model on the
    zero-padded window (Alg. 1/2 literally, O(T) per decision). Models override
    :meth:`TactileModel.streamer` with incremental versions (their own :meth:`update` and
    :meth:`_compute_output`) whose cost does not grow with T; tests check both agree.
    """

    def __init__(self, model: 'TactileModel', batch_size: int = 1):
        self.model = model
        self.batch_size = batch_size
        self.reset()

    def reset(self) -> None:
        """Start a new window (no bins seen)."""
        k = self.model.config['kwargs']
        self.t = 0
        self._x = torch.zeros(self.batch_size, k['n_locations'], k['n_channels'],
                              k['n_steps'])
        self._out: ModelOutput | None = None

    def update(self, frame: Tensor) -> None:
        """Feed one bin ``frame: (N, L, C)`` (state only; no decision computed).

        Raises:
            ValueError: if more than ``n_steps`` bins are fed without :meth:`reset`.
        """
        if self.t >= self._x.shape[-1]:
            raise ValueError(f'window full ({self.t} bins): call reset() for a new window')
        self._x[..., self.t] = frame
        self.t += 1
        self._out = None

    def update_seq(self, x_seq: Tensor) -> None:
        """Feed ``k`` bins ``x_seq: (k, N, L, C)`` in order: :meth:`update` on each (a
        model's streamer may fuse them, with the same state afterwards).

        Raises:
            ValueError: as :meth:`update`.
        """
        for frame in x_seq:
            self.update(frame)

    def output(self) -> ModelOutput:
        """The running decision after the bins fed so far (computed once per bin).

        Raises:
            ValueError: before the first bin.
        """
        if self.t == 0:
            raise ValueError(f'{getattr(self.model, "name", "model")} streamer: no bin fed '
                             'since reset()')
        if self._out is None:
            with torch.no_grad():
                self._out = self._compute_output()
        return self._out

    def _compute_output(self) -> ModelOutput:
        return self.model.running_output(self.model(self._x), self.t)

    def step(self, frame: Tensor) -> ModelOutput:
        """Feed one bin ``frame: (N, L, C)``; return the running decision at this time
        (:meth:`update` then :meth:`output`).

        Raises:
            ValueError: if more than ``n_steps`` bins are fed without :meth:`reset`.
        """
        self.update(frame)
        return self.output()


class TactileModel(nn.Module):
    """Base class. Subclasses set ``name`` and implement ``forward`` and ``loss``.

    Args:
        n_locations: L, number of taxels (39 one finger, 78 two fingers).
        n_channels: C, channels per location (2 polarities).
        n_steps: T, time bins per window.
        n_classes: K.
        **hparams: model-specific hyper-parameters (JSON-serialisable), stored in
            ``self.config`` so a checkpoint can rebuild the model exactly.
    """

    name: ClassVar[str] = ''
    #: default training recipe (optimizer, lr, schedule, batch size, epochs...) for train.py
    TRAIN_DEFAULTS: ClassVar[dict[str, Any]] = {
        'optimizer': 'adam', 'lr': 1e-3, 'weight_decay': 0.0, 'batch_size': 8,
        'epochs': 100, 'lr_step': 40, 'lr_gamma': 0.1,
    }
    #: samples per forward pass when only accuracy is needed (evaluation, the per-epoch
    #: validation / test logs): a CPU-cache size, not a memory limit (see LIFGNN)
    EVAL_BATCH_SIZE: ClassVar[int] = 64

    def __init__(self, *, n_locations: int, n_channels: int, n_steps: int, n_classes: int,
                 **hparams: Any):
        super().__init__()
        self.n_locations, self.n_channels = n_locations, n_channels
        self.n_steps, self.n_classes = n_steps, n_classes
        self.config = {'name': self.name, 'kwargs': dict(
            n_locations=n_locations, n_channels=n_channels, n_steps=n_steps,
            n_classes=n_classes, **hparams)}

    def check_input(self, x: Tensor) -> None:
        """Raise a ValueError naming the expected ``(N, L, C, T)`` layout on a mismatch."""
        want = (self.n_locations, self.n_channels, self.n_steps)
        if x.dim() != 4 or tuple(x.shape[1:]) != want:
            raise ValueError(f'{self.name}: expected x of shape (N, L={want[0]}, '
                             f'C={want[1]}, T={want[2]}), got {tuple(x.shape)}')

    def forward(self, x: Tensor) -> ModelOutput:  # pragma: no cover - abstract
        raise NotImplementedError

    def loss(self, out: ModelOutput, y: Tensor) -> Tensor:  # pragma: no cover - abstract
        """Training loss of a batch; ``y: (N,)`` class indices."""
        raise NotImplementedError

    @torch.no_grad()
    def predict(self, x: Tensor) -> Tensor:
        """``(N,)`` predicted classes."""
        return self(x).scores.argmax(-1)

    def running_output(self, out: ModelOutput, t: int) -> ModelOutput:
        """Decision after ``t`` of ``T`` bins given the output on the zero-padded window.

        Hybrids override this with their time-weighted outputs (eqs. 20, 21).
        """
        return out

    def window_scorer(self) -> Callable[[Tensor], Tensor]:
        """``score(x (N, L, C, T)) -> (N, K)``: the decision after a whole window,
        ``running_output(self(x), T).scores`` without autograd, with the model's current
        weights. Models with a faster inference-only path override it (the live slip
        engine decides every window through it)."""
        @torch.no_grad()
        def score(x: Tensor) -> Tensor:
            return self.running_output(self(x), self.n_steps).scores
        return score

    @torch.no_grad()
    def timestep_scores(self, x: Tensor) -> dict[str, Tensor]:
        """Timestep-wise inference (Alg. 1, 2): for t = 1..T, the decision vectors using
        only the first t bins (the rest zero-padded).

        Returns:
            name -> ``(T, N, K)``: every branch, ``'hybrid'`` (plain scores) and, where
            the model defines it, ``'time_weighted'``.
        """
        self.check_input(x)
        return self.timestep_scores_at(x, range(1, x.shape[-1] + 1))

    @torch.no_grad()
    def timestep_scores_at(self, x: Tensor, ts: Iterable[int]) -> dict[str, Tensor]:
        """Alg. 1/2 literally, at chosen times only: for each t in ``ts`` the decisions
        on the first t bins (the rest zero-padded); name -> ``(len(ts), N, K)``, the same
        names as :meth:`timestep_scores`."""
        rows: dict[str, list[Tensor]] = {}
        for t in ts:
            xt = torch.zeros_like(x)
            xt[..., :t] = x[..., :t]
            out = self(xt)
            run = self.running_output(out, t)
            named = {**out.branches, 'hybrid': out.scores}
            if run is not out:
                # the running decision after t bins replaces the padded-window outputs
                # (e.g. a time branch's rate over its first t steps, not over all T)
                named.update(run.branches)
                if not run.branches:
                    named['hybrid'] = run.scores
                elif not any(run.scores is v for v in run.branches.values()):
                    named['time_weighted'] = run.scores
            for k, v in named.items():
                rows.setdefault(k, []).append(v)
        return {k: torch.stack(v) for k, v in rows.items()}

    def synops_layers(self) -> list[SynLayer]:
        """The synaptic layers of this model for SynOps / energy (see :class:`SynLayer`).

        Raises:
            NotImplementedError: for models that do not describe their layers.
        """
        raise NotImplementedError(f'{self.name}: synops_layers() not implemented')

    def streamer(self, batch_size: int = 1) -> Streamer:
        """A live streamer (see :class:`Streamer`)."""
        return Streamer(self, batch_size)
