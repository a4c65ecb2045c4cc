"""Seed ensembles served as one model: ``ensemble`` = K trained members of one architecture,
whose decision is the mean of the members' decision vectors.

The members are whole models (their configs nested in the ensemble's, so one checkpoint
rebuilds them all); they are trained one by one (``lsn-ros train --ensemble K``: seeds
``seed .. seed+K-1``) or combined from checkpoints (``lsn-ros ensemble``), never jointly:
the ensemble has no loss. Every model API call is the members' calls, averaged:
``forward`` (scores and each branch), :meth:`running_output` (eqs. 20/21 of each member,
then the mean), :meth:`window_scorer` and the live :class:`EnsembleStreamer`; the
SynOps layers are the members' layers (names prefixed ``m<i>.``), so the energy of an
ensemble is the sum of its members'. Cost: K times one member's, at inference and live.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable, Sequence

import torch
from torch import nn, Tensor

from .base import ModelOutput, Streamer, SynLayer, TactileModel
from .registry import model_from_config, register

__all__ = ['Ensemble', 'EnsembleOutput', 'EnsembleStreamer', 'ensemble_of']

#: the constructor arguments every member must share with the ensemble
SHAPE_KEYS = ('n_locations', 'n_channels', 'n_steps', 'n_classes')


@dataclass
class EnsembleOutput(ModelOutput):
    """A :class:`ModelOutput` whose scores / branches are the members' means; ``members``
    holds each member's own output (for :meth:`Ensemble.running_output`)."""

    members: list[ModelOutput] = field(default_factory=list)


def _mean(outs: Sequence[ModelOutput]) -> EnsembleOutput:
    """Scores and the branches every member has, averaged; spikes keyed ``m<i>.<name>``."""
    common = set.intersection(*(set(o.branches) for o in outs)) if outs else set()
    return EnsembleOutput(
        scores=torch.stack([o.scores for o in outs]).mean(0),
        branches={k: torch.stack([o.branches[k] for o in outs]).mean(0)
                  for k in sorted(common)},
        spikes={f'm{i}.{k}': v for i, o in enumerate(outs) for k, v in o.spikes.items()},
        members=list(outs))


@register('ensemble')
class Ensemble(TactileModel):
    """K members of one registered architecture; the decision is the mean of their scores.

    Args:
        n_locations, n_channels, n_steps, n_classes: as every model; each member's config
            must have the same values.
        members: the members' ``model.config`` dicts (``{'name', 'kwargs'}``), K ≥ 1.

    Raises:
        ValueError: no members, members of different architectures, a member that is
            itself an ensemble, or a member whose shape differs from the ensemble's.
    """

    def __init__(self, *, n_locations: int, n_channels: int, n_steps: int, n_classes: int,
                 members: list[dict[str, Any]]):
        members = [{'name': c['name'], 'kwargs': dict(c['kwargs'])} for c in members]
        if not members:
            raise ValueError('ensemble: needs at least one member')
        names = sorted({c['name'] for c in members})
        if len(names) != 1 or names[0] == 'ensemble':
            raise ValueError(f'ensemble: members must share one architecture (not an '
                             f'ensemble), got {names}')
        shape = dict(n_locations=n_locations, n_channels=n_channels, n_steps=n_steps,
                     n_classes=n_classes)
        for i, c in enumerate(members):
            diff = {k: c['kwargs'].get(k) for k in SHAPE_KEYS
                    if c['kwargs'].get(k) != shape[k]}
            if diff:
                raise ValueError(f'ensemble: member {i} has {diff}, the ensemble {shape}')
        super().__init__(**shape, members=members)
        self.members = nn.ModuleList(model_from_config(c) for c in members)
        self.member_name = names[0]
        self.EVAL_BATCH_SIZE = self.members[0].EVAL_BATCH_SIZE

    def forward(self, x: Tensor) -> EnsembleOutput:
        """The members' outputs on ``x (N, L, C, T)``, averaged (:class:`EnsembleOutput`)."""
        self.check_input(x)
        return _mean([m(x) for m in self.members])

    def loss(self, out: ModelOutput, y: Tensor) -> Tensor:
        """Not trainable as one model.

        Raises:
            NotImplementedError: always; train the members (``lsn-ros train --ensemble``).
        """
        raise NotImplementedError('an ensemble is not trained jointly: train its members '
                                  '(lsn-ros train --ensemble K) or combine checkpoints '
                                  '(lsn-ros ensemble)')

    def running_output(self, out: ModelOutput, t: int) -> ModelOutput:
        """Each member's decision after ``t`` of T bins, averaged."""
        if not isinstance(out, EnsembleOutput) or len(out.members) != len(self.members):
            raise ValueError('ensemble: running_output needs the ensemble forward output')
        return _mean([m.running_output(o, t) for m, o in zip(self.members, out.members)])

    def window_scorer(self) -> Callable[[Tensor], Tensor]:
        """The mean of the members' whole-window scorers (each its fastest path)."""
        scorers = [m.window_scorer() for m in self.members]

        @torch.no_grad()
        def score(x: Tensor) -> Tensor:
            return torch.stack([s(x) for s in scorers]).mean(0)
        return score

    def streamer(self, batch_size: int = 1) -> 'EnsembleStreamer':
        """One streamer per member, their outputs averaged (:class:`EnsembleStreamer`)."""
        return EnsembleStreamer(self, batch_size)

    def synops_layers(self) -> list[SynLayer]:
        """Every member's layers, names and spike keys prefixed ``m<i>.``."""
        out = []
        for i, m in enumerate(self.members):
            for layer in m.synops_layers():
                inp = layer.input if layer.input == 'input' else f'm{i}.{layer.input}'
                out.append(SynLayer(f'm{i}.{layer.name}', layer.m, layer.c, inp, layer.axis,
                                    layer.steps, layer.spiking))
        return out


class EnsembleStreamer(Streamer):
    """Live inference of an :class:`Ensemble`: every call goes to each member's own
    (incremental) streamer; :meth:`output` is the mean of their outputs."""

    def __init__(self, model: Ensemble, batch_size: int = 1):
        self.parts = [m.streamer(batch_size) for m in model.members]
        super().__init__(model, batch_size)

    def reset(self) -> None:
        """Start a new window in every member."""
        self.t = 0
        self._out = None
        for p in self.parts:
            p.reset()

    def update(self, frame: Tensor) -> None:
        """Feed one bin ``frame: (N, L, C)`` to every member.

        Raises:
            ValueError: if more than ``n_steps`` bins are fed without :meth:`reset`.
        """
        for p in self.parts:
            p.update(frame)
        self.t += 1
        self._out = None

    def update_seq(self, x_seq: Tensor) -> None:
        """Feed ``k`` bins ``x_seq: (k, N, L, C)`` to every member (each its fused path).

        Raises:
            ValueError: as :meth:`update`.
        """
        for p in self.parts:
            p.update_seq(x_seq)
        self.t += int(x_seq.shape[0])
        self._out = None

    def _compute_output(self) -> ModelOutput:
        return _mean([p.output() for p in self.parts])


def ensemble_of(models: Sequence[TactileModel]) -> Ensemble:
    """An :class:`Ensemble` holding copies of ``models``' configs and weights.

    Raises:
        ValueError: as :class:`Ensemble` (different architectures or shapes).
    """
    if not models:
        raise ValueError('ensemble: needs at least one member')
    kw = models[0].config['kwargs']
    ens = Ensemble(**{k: kw[k] for k in SHAPE_KEYS}, members=[m.config for m in models])
    for dst, src in zip(ens.members, models):
        dst.load_state_dict(src.state_dict())
    return ens.eval()
