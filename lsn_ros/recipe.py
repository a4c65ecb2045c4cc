"""The training recipe, apart from the epoch loop (:func:`lsn_ros.train.fit`).

A recipe is the model's ``TRAIN_DEFAULTS`` with overrides (:func:`resolve_recipe`, keys
:data:`RECIPE_KEYS`, documented in :mod:`lsn_ros.train`): the optimiser
(:func:`make_optimizer`), the learning-rate schedule (:func:`make_scheduler`), the
training-time model options (:func:`apply_train_options`: dropout, label smoothing, loss
scale), precision (:data:`PRECISIONS`), augmentation (:func:`augment`), the weight EMA
(:func:`ema_update`, :class:`Swapped`), weight averaging (:func:`swa_update`), the loop's
checked settings (:func:`loop_options`, :func:`autocast`) and the CLI flags shared by
``lsn-ros train`` and ``crossval`` (:func:`add_recipe_flags`, :func:`recipe_flags`).

Imports only torch and :mod:`lsn_ros.snn`.
"""
from __future__ import annotations

import argparse
from dataclasses import dataclass
import functools
import math
from typing import Any, Iterable

import torch
from torch import Tensor

from .snn.base import TactileModel

#: keys a recipe may hold (anything else is rejected, so typos fail loudly)
RECIPE_KEYS = ('optimizer', 'lr', 'weight_decay', 'amsgrad', 'momentum', 'batch_size',
               'epochs', 'lr_step', 'lr_gamma', 'grad_clip', 'alpha', 'eps', 'betas',
               'precision', 'spike_drop', 'time_shift', 'dropout', 'label_smoothing',
               'ema', 'loss_scale', 'patience', 'swa', 'step_loss', 'mixup')

#: recipe key -> (model attribute, default, allowed values or range) of the training-time
#: model options :func:`apply_train_options` sets
TRAIN_OPTIONS: dict[str, tuple[str, Any, Any]] = {
    'dropout': ('hidden_dropout', 0.0, (0.0, 1.0)),
    'label_smoothing': ('label_smoothing', 0.0, (0.0, 1.0)),
    'loss_scale': ('loss_scale', 'paper', ('paper', 'slayer')),
    'step_loss': ('step_loss', 'window', ('window', 'steps', 'prefix')),
}
#: ``loss_scale`` values
LOSS_SCALES = TRAIN_OPTIONS['loss_scale'][2]

#: ``precision`` recipe values: ``fp32`` (default), or ``bf16`` = mixed precision
#: (``torch.autocast``: the linear maps in bfloat16, membrane potentials, losses and the
#: fp32 master weights in float32; used for the forward/backward passes of training and
#: the per-epoch test log, never for validation or the final evaluation)
PRECISIONS = ('fp32', 'bf16')
#: the recipe value that follows the hardware (:func:`choose_precision`): ``bf16`` where
#: the device computes bfloat16 natively, else ``fp32``
AUTO_PRECISION = 'auto'
#: CPU feature flags (``/proc/cpuinfo`` ``flags`` on x86, ``Features`` on aarch64) that
#: mean native bfloat16 arithmetic: AVX-512 BF16, AMX tiles for bf16, Arm BF16
NATIVE_BF16_FLAGS = ('avx512_bf16', 'amx_bf16', 'bf16')


def resolve_recipe(model: TactileModel | type[TactileModel],
                   overrides: dict[str, Any] | None = None) -> dict[str, Any]:
    """The model's ``TRAIN_DEFAULTS`` with ``overrides`` (``None`` values ignored)."""
    recipe = dict(TactileModel.TRAIN_DEFAULTS)
    recipe.update(getattr(model, 'TRAIN_DEFAULTS', {}) or {})
    for k, v in (overrides or {}).items():
        if v is not None:
            recipe[k] = v
    unknown = sorted(set(recipe) - set(RECIPE_KEYS))
    if unknown:
        raise ValueError(f'unknown training recipe keys {unknown}; known: {RECIPE_KEYS}')
    return recipe


@dataclass(frozen=True)
class CpuInfo:
    """The CPU as ``/proc/cpuinfo`` describes it (:func:`parse_cpuinfo`).

    Attributes:
        model: the model name (``'AMD EPYC 7B13'``), or the platform's processor string
            where the text names none.
        flags: feature flags of the first processor (x86 ``flags``, aarch64 ``Features``).
        source: where the flags came from (``'/proc/cpuinfo'``, or ``'unavailable'``).
    """

    model: str
    flags: frozenset[str]
    source: str


def parse_cpuinfo(text: str, source: str = '/proc/cpuinfo') -> CpuInfo:
    """Read the model name and the feature flags of the first processor in ``text``
    (the format of Linux ``/proc/cpuinfo``); an empty text gives no flags."""
    import platform
    model, flags = '', None
    for line in text.splitlines():
        key, sep, value = line.partition(':')
        if not sep:
            continue
        key = key.strip().lower()
        if key in ('model name', 'hardware') and not model:
            model = value.strip()
        elif key in ('flags', 'features') and flags is None:
            flags = frozenset(value.split())
    return CpuInfo(model=model or platform.processor() or platform.machine(),
                   flags=flags or frozenset(), source=source if flags is not None
                   else 'unavailable')


@functools.cache
def cpu_info(path: str = '/proc/cpuinfo') -> CpuInfo:
    """This machine's :class:`CpuInfo` (read once per process; no flags where ``path``
    cannot be read, e.g. on macOS or Windows)."""
    try:
        with open(path, encoding='utf-8', errors='replace') as f:
            return parse_cpuinfo(f.read(), path)
    except OSError:
        return parse_cpuinfo('', path)


def native_bf16_features(flags: Iterable[str]) -> tuple[str, ...]:
    """The :data:`NATIVE_BF16_FLAGS` among ``flags`` (empty: no native bfloat16)."""
    have = set(flags)
    return tuple(f for f in NATIVE_BF16_FLAGS if f in have)


@dataclass(frozen=True)
class PrecisionChoice:
    """The training precision of a run and why (:func:`choose_precision`).

    Attributes:
        precision: ``'fp32'`` or ``'bf16'``, what the training passes run in.
        requested: the recipe's value: ``'auto'``, ``'fp32'`` or ``'bf16'``.
        reason: one line for the log and the records.
        device: the device type the choice was made for (``'cpu'``, ``'cuda'``).
        cpu: the CPU model name.
        features: the native-bf16 flags found (empty: none).
    """

    precision: str
    requested: str
    reason: str
    device: str
    cpu: str
    features: tuple[str, ...]

    def to_dict(self) -> dict[str, Any]:
        """JSON-able form for reports and checkpoint provenance."""
        return {'precision': self.precision, 'requested': self.requested,
                'reason': self.reason, 'device': self.device, 'cpu': self.cpu,
                'features': list(self.features)}


def choose_precision(requested: str | None, device: torch.device | str = 'cpu', *,
                     cpu: CpuInfo | None = None) -> PrecisionChoice:
    """The precision the training passes run in.

    ``'fp32'`` / ``'bf16'`` are kept as asked. ``'auto'`` picks ``'bf16'`` where the
    device computes bfloat16 natively (a CPU with one of :data:`NATIVE_BF16_FLAGS`; a
    CUDA device for which ``torch.cuda.is_bf16_supported(including_emulation=False)``
    holds) and ``'fp32'`` elsewhere: without native units, bf16 is emulated and slower
    than fp32.

    Args:
        requested: the recipe's ``precision`` (``None`` = ``'fp32'``).
        device: the training device.
        cpu: the CPU to judge (default: :func:`cpu_info` of this machine); pass a
            :func:`parse_cpuinfo` result to decide for another CPU.

    Raises:
        ValueError: ``requested`` is none of :data:`PRECISIONS` nor ``'auto'``.
    """
    req = str(requested or 'fp32')
    if req not in PRECISIONS + (AUTO_PRECISION,):
        raise ValueError(f'precision must be one of {PRECISIONS + (AUTO_PRECISION,)}, '
                         f'got {req!r}')
    dev = torch.device(device)
    cpu = cpu or cpu_info()
    feats = native_bf16_features(cpu.flags)
    if dev.type == 'cuda':
        native = bool(torch.cuda.is_available()
                      and torch.cuda.is_bf16_supported(including_emulation=False))
        where = f'CUDA device {dev}'
    else:
        native = bool(feats)
        where = f'the CPU ({cpu.model})'
    has = (f'computes bf16 natively ({", ".join(feats) or "is_bf16_supported"})' if native
           else f'has no native bf16 (none of {", ".join(NATIVE_BF16_FLAGS)} in '
                f'{cpu.source if dev.type != "cuda" else "its capabilities"})')
    if req == AUTO_PRECISION:
        prec = 'bf16' if native else 'fp32'
        reason = f'auto: {where} {has}'
    else:
        prec = req
        asked = 'as asked (recipe or --precision)' if requested else "(the recipe's default)"
        reason = f'{req} {asked}; {where} {has}'
        if req == 'bf16' and not native:
            reason += ': bf16 is emulated there, slower than fp32'
    return PrecisionChoice(precision=prec, requested=req, reason=reason, device=dev.type,
                           cpu=cpu.model, features=feats)


def resolve_precision(recipe: dict[str, Any], device: torch.device | str = 'cpu', *,
                      cpu: CpuInfo | None = None) -> tuple[dict[str, Any], PrecisionChoice]:
    """``recipe`` with an ``'auto'`` precision replaced by :func:`choose_precision`'s
    pick, and that choice. A recipe without a ``precision`` key keeps none (it trains in
    fp32); an explicit ``fp32`` / ``bf16`` is kept.

    Raises:
        ValueError: an unknown precision.
    """
    choice = choose_precision(recipe.get('precision'), device, cpu=cpu)
    out = dict(recipe)
    if 'precision' in out and out['precision'] is not None:
        out['precision'] = choice.precision
    return out, choice


def _fusable(params: list[torch.nn.Parameter]) -> bool:
    """True when torch's fused Adam kernel can update every parameter (floating point, on
    CPU or CUDA, all on one device). One kernel per step instead of ~10 ``foreach`` passes
    over the weights; the update equals the ``foreach`` one to rounding (~3e-8 after 20
    steps)."""
    devs = {p.device for p in params}
    return (len(devs) == 1 and next(iter(devs)).type in ('cpu', 'cuda')
            and all(p.dtype.is_floating_point for p in params))


def make_optimizer(params: Iterable[torch.nn.Parameter],
                   recipe: dict[str, Any]) -> torch.optim.Optimizer:
    """Optimizer from a recipe (``adam`` with ``amsgrad``, ``rmsprop`` with L2, ...)."""
    name = str(recipe.get('optimizer', 'adam')).lower()
    lr, wd = float(recipe['lr']), float(recipe.get('weight_decay', 0.0) or 0.0)
    extra = {}
    if recipe.get('eps') is not None:
        extra['eps'] = float(recipe['eps'])
    if name in ('adam', 'adamw'):
        if recipe.get('betas') is not None:
            extra['betas'] = tuple(recipe['betas'])
        cls = torch.optim.Adam if name == 'adam' else torch.optim.AdamW
        params = list(params)
        return cls(params, lr=lr, weight_decay=wd, amsgrad=bool(recipe.get('amsgrad')),
                   fused=_fusable(params) or None, **extra)
    if name == 'rmsprop':
        if recipe.get('alpha') is not None:
            extra['alpha'] = float(recipe['alpha'])
        return torch.optim.RMSprop(params, lr=lr, weight_decay=wd,
                                   momentum=float(recipe.get('momentum') or 0.0), **extra)
    if name == 'sgd':
        return torch.optim.SGD(params, lr=lr, weight_decay=wd,
                               momentum=float(recipe.get('momentum') or 0.0))
    raise ValueError(f'unknown optimizer {name!r}; use adam, adamw, rmsprop or sgd')


def make_scheduler(opt: torch.optim.Optimizer,
                   recipe: dict[str, Any]) -> torch.optim.lr_scheduler.LRScheduler:
    """StepLR (×``lr_gamma`` every ``lr_step`` epochs), or constant if ``lr_step`` is 0."""
    step = int(recipe.get('lr_step') or 0)
    if step <= 0:
        return torch.optim.lr_scheduler.LambdaLR(opt, lambda e: 1.0)
    return torch.optim.lr_scheduler.StepLR(opt, step_size=step,
                                           gamma=float(recipe.get('lr_gamma', 0.1)))


@dataclass(frozen=True)
class LoopOptions:
    """The recipe values the epoch loop reads, checked once (:func:`loop_options`)."""

    epochs: int
    batch_size: int
    precision: str
    spike_drop: float
    time_shift: int
    ema: float
    patience: int
    swa: int = 0
    mixup: float = 0.0

    def in_swa(self, epoch: int) -> bool:
        """Whether 0-based ``epoch`` is one of the last ``swa`` epochs (averaged)."""
        return bool(self.swa) and epoch >= self.epochs - self.swa

    @property
    def augment(self) -> dict[str, Any]:
        """:func:`augment` keyword arguments (both 0 = no augmentation)."""
        return {'spike_drop': self.spike_drop, 'time_shift': self.time_shift}


def loop_options(recipe: dict[str, Any], select: str = 'final') -> LoopOptions:
    """Check and read a resolved recipe's loop settings: epochs, batch size, precision,
    augmentation, EMA decay and early-stopping patience.

    Raises:
        ValueError: a value out of range, an unknown precision, or ``patience`` without
            ``select='val'``.
    """
    n_epochs, bs = int(recipe['epochs']), int(recipe['batch_size'])
    if bs < 1 or n_epochs < 0:
        raise ValueError(f'batch_size must be ≥ 1 and epochs ≥ 0, got {bs}, {n_epochs}')
    precision = str(recipe.get('precision') or 'fp32')
    if precision not in PRECISIONS:
        raise ValueError(f'precision must be one of {PRECISIONS}, got {precision!r}')
    aug = {'spike_drop': float(recipe.get('spike_drop') or 0.0),
           'time_shift': int(recipe.get('time_shift') or 0)}
    if not 0.0 <= aug['spike_drop'] < 1.0 or aug['time_shift'] < 0:
        raise ValueError(f'spike_drop must be in [0, 1) and time_shift ≥ 0, got {aug}')
    ema_decay = float(recipe.get('ema') or 0.0)
    patience = int(recipe.get('patience') or 0)
    if not 0.0 <= ema_decay < 1.0 or patience < 0:
        raise ValueError(f'ema must be in [0, 1) and patience >= 0, got {ema_decay}, '
                         f'{patience}')
    if patience and select != 'val':
        raise ValueError("patience (early stopping) needs select='val' and a val_ds")
    swa = int(recipe.get('swa') or 0)
    if not 0 <= swa <= n_epochs or (swa and ema_decay):
        raise ValueError(f'swa must be in [0, epochs={n_epochs}] and not combined with '
                         f'ema, got swa={swa}, ema={ema_decay}')
    mix = float(recipe.get('mixup') or 0.0)
    if not (mix >= 0.0 and math.isfinite(mix)):
        raise ValueError(f'mixup (the Beta(a, a) parameter) must be a finite a >= 0 '
                         f'(0 = off), got {mix}')
    return LoopOptions(epochs=n_epochs, batch_size=bs, precision=precision,
                       spike_drop=aug['spike_drop'], time_shift=aug['time_shift'],
                       ema=ema_decay, patience=patience, swa=swa, mixup=mix)


def autocast(device: torch.device, precision: str) -> torch.autocast:
    """The training passes' precision context: bf16 autocast, or a no-op for fp32."""
    return torch.autocast(device.type, dtype=torch.bfloat16, enabled=precision == 'bf16')


def apply_train_options(model: TactileModel, recipe: dict[str, Any]) -> None:
    """Set the recipe's training-time model options (:data:`TRAIN_OPTIONS`) on ``model``.

    Raises:
        ValueError: a value out of range, or a non-default option the model does not have
            (e.g. ``label_smoothing`` on an SRM model).
    """
    for key, (attr, default, allowed) in TRAIN_OPTIONS.items():
        v = recipe.get(key)
        v = default if v is None else v
        if isinstance(default, float):
            v = float(v)
            lo, hi = allowed
            if not lo <= v < hi:
                raise ValueError(f'{key} must be in [{lo}, {hi}), got {v}')
        elif v not in allowed:
            raise ValueError(f'{key} must be one of {allowed}, got {v!r}')
        elif v not in getattr(model, 'TRAIN_OPTION_VALUES', {}).get(key, allowed):
            raise ValueError(f'{model.name}: {key} {v!r} is not an option of this model; '
                             f"it takes {model.TRAIN_OPTION_VALUES[key]}")
        if hasattr(model, attr):
            setattr(model, attr, v)
        elif v != default:
            raise ValueError(f'{model.name}: the model has no {key} option (recipe {key}='
                             f'{v!r}); leave it at {default!r}')


@torch.no_grad()
def ema_update(ema: dict[str, Tensor], model: torch.nn.Module, decay: float) -> None:
    """``ema ← decay · ema + (1 − decay) · weights`` for every floating tensor of
    ``model``'s state (the others copied)."""
    for k, v in model.state_dict().items():
        if v.dtype.is_floating_point:
            ema[k].mul_(decay).add_(v.detach(), alpha=1.0 - decay)
        else:
            ema[k].copy_(v)


@torch.no_grad()
def swa_update(avg: dict[str, Tensor] | None, model: torch.nn.Module,
               n_averaged: int) -> dict[str, Tensor]:
    """Stochastic weight averaging (Izmailov et al. 2018, "Averaging Weights Leads to
    Wider Optima and Better Generalization", UAI): the uniform mean of ``n_averaged + 1``
    weight sets, ``avg ← avg + (weights − avg) / (n_averaged + 1)`` for every floating
    tensor of ``model``'s state (the others copied). ``avg`` None (or ``n_averaged`` 0)
    starts the mean at the current weights. Returns the (updated) mean."""
    sd = model.state_dict()
    if avg is None or n_averaged == 0:
        return {k: v.detach().clone() for k, v in sd.items()}
    for k, v in sd.items():
        if v.dtype.is_floating_point:
            avg[k].add_(v.detach() - avg[k], alpha=1.0 / (n_averaged + 1))
        else:
            avg[k].copy_(v)
    return avg


class Swapped:
    """``with Swapped(model, state):`` the model holds ``state`` inside, its own weights
    after (for evaluating the EMA weights; ``state`` None = no-op)."""

    def __init__(self, model: torch.nn.Module, state: dict[str, Tensor] | None):
        self.model, self.state, self.live = model, state, None

    def __enter__(self) -> None:
        if self.state is not None:
            self.live = {k: v.detach().clone() for k, v in self.model.state_dict().items()}
            self.model.load_state_dict(self.state)

    def __exit__(self, *exc: Any) -> None:
        if self.live is not None:
            self.model.load_state_dict(self.live)


@torch.no_grad()
def augment(x: Tensor, *, spike_drop: float = 0.0, time_shift: int = 0,
            generator: torch.Generator | None = None) -> Tensor:
    """Training-time augmentation of a batch of spike tensors ``x (N, L, C, T)``.

    * ``spike_drop`` p: every input spike is deleted with probability p (a sensor that
      misses events);
    * ``time_shift`` s: each sample is shifted along time by a uniform integer in
      ``[-s, s]`` bins, zero-filled (the grasp starts a little earlier or later in its
      window).

    Both are off at 0 (the published recipes use none) and never applied to evaluation.
    """
    if time_shift:
        s = int(time_shift)
        n, T = x.shape[0], x.shape[-1]
        shifts = torch.randint(-s, s + 1, (n,), generator=generator)
        out = torch.zeros_like(x)
        for k, d in enumerate(shifts.tolist()):
            if d >= 0:
                out[k, ..., d:] = x[k, ..., :T - d]
            else:
                out[k, ..., :T + d] = x[k, ..., -d:]
        x = out
    if spike_drop:
        keep = torch.rand(x.shape, generator=generator, device='cpu') >= float(spike_drop)
        x = x * keep.to(device=x.device, dtype=x.dtype)
    return x


def time_cutmix(x: Tensor, *, alpha: float, generator: torch.Generator | None = None
                ) -> tuple[Tensor, Tensor, float]:
    """Mix a batch of spike tensors ``x (N, L, C, T)`` by pasting time blocks between
    samples (CutMix, Yun et al., ICCV 2019, along the time axis of event data as in
    EventMix, Shen et al., Pattern Recognition 2023).

    One ``λ ~ Beta(alpha, alpha)`` per batch: a block of ``round((1 - λ)·T)`` consecutive
    bins, at a uniform start, is copied into every sample from its partner in a random
    permutation of the batch; everything else stays. Spikes stay 0 / 1 (no blending), and
    a mixed sample's evidence is its own outside the block and its partner's inside it.

    Args:
        x: the batch (after any other augmentation).
        alpha: the Beta parameter (> 0; 1 = λ uniform).
        generator: draws λ, the permutation and the start (CPU generator).

    Returns:
        ``(x_mixed, partner, lam)``: the mixed batch, ``partner (N,)`` the index of each
        sample's partner in ``x``, and ``lam`` the share of bins each sample keeps (its
        loss weight; the partner's label gets ``1 - lam``).
    """
    n, T = x.shape[0], x.shape[-1]
    lam = _beta(alpha, generator)
    width = int(round((1.0 - lam) * T))
    partner = torch.randperm(n, generator=generator)
    start = int(torch.randint(0, T - width + 1, (1,), generator=generator))
    out = x.clone()
    if width:
        out[..., start:start + width] = x[..., start:start + width][partner.to(x.device)]
    return out, partner, 1.0 - width / T


def _beta(alpha: float, generator: torch.Generator | None) -> float:
    """A ``Beta(alpha, alpha)`` draw seeded from ``generator`` (torch's distributions take
    no generator: numpy's Beta, seeded by one draw of it)."""
    import numpy as np
    seed = int(torch.randint(0, 2 ** 62, (1,), generator=generator))
    return float(np.random.default_rng(seed).beta(float(alpha), float(alpha)))


def add_recipe_flags(p: argparse.ArgumentParser) -> None:
    """``--precision``, ``--spike-drop``, ``--time-shift`` (``lsn-ros train`` and
    ``crossval``); :func:`recipe_flags` reads them back as recipe overrides."""
    p.add_argument('--precision', default=None, choices=list(PRECISIONS) + [AUTO_PRECISION],
                   help="training passes in fp32 or bf16 mixed precision; auto: bf16 where "
                        "the CPU / GPU computes it natively, else fp32 (default: the "
                        "model's recipe: auto for the LIF-GNN family, fp32 for the others)")
    p.add_argument('--spike-drop', type=float, default=None, metavar='P',
                   help='augmentation: delete each training input spike with probability P')
    p.add_argument('--time-shift', type=int, default=None, metavar='BINS',
                   help='augmentation: shift each training sample by up to ±BINS bins')
    p.add_argument('--dropout', type=float, default=None, metavar='P',
                   help='dropout P on hidden spikes during training (LIF-GNN, SRM models)')
    p.add_argument('--label-smoothing', type=float, default=None, metavar='EPS',
                   help='MSE targets (1-EPS)*one_hot + EPS/K (LIF-GNN models)')
    p.add_argument('--ema', type=float, default=None, metavar='DECAY',
                   help='evaluate / keep an exponential moving average of the weights')
    p.add_argument('--loss-scale', default=None, choices=list(LOSS_SCALES),
                   help="SRM models: 'paper' (eq. 17/18, batch mean) or 'slayer' "
                        '(numSpikes: PSP-weighted, batch sum)')
    p.add_argument('--swa', type=int, default=None, metavar='N',
                   help='stochastic weight averaging: the final weights are the mean of '
                        'the weights after each of the last N epochs (validation logs the '
                        'mean during them, and the live weights and the snapshot ensemble '
                        'of those epochs beside it)')
    p.add_argument('--step-loss', default=None, choices=list(TRAIN_OPTIONS['step_loss'][2]),
                   help="LIF-GNN models: 'window' (eq. 19 on O', the paper) or 'steps' "
                        "(eq. 19 at every time step of the spatial branch, fused with O2', "
                        'averaged over t: temporal efficient training, Deng et al. 2022); '
                        "hybrid_srm_fc: 'window' (eq. 18) or 'prefix' (eq. 18 after every "
                        'labelled prefix; needs per-prefix labels, which slip onset windows '
                        'have and bags do not)')
    p.add_argument('--mixup', type=float, default=None, metavar='ALPHA',
                   help='augmentation: time-block CutMix of spike trains, the kept share '
                        'of bins ~ Beta(ALPHA, ALPHA) per batch, the loss mixed in the same '
                        'shares (0 = off)')
    p.add_argument('--patience', type=int, default=None, metavar='E',
                   help='with validation selection: stop after E epochs without a better '
                        'validation accuracy')


def recipe_flags(args: argparse.Namespace) -> dict[str, Any]:
    """The recipe overrides of :func:`add_recipe_flags` (``None`` = the model's)."""
    return {'precision': args.precision, 'spike_drop': args.spike_drop,
            'time_shift': args.time_shift, 'dropout': args.dropout,
            'label_smoothing': args.label_smoothing, 'ema': args.ema,
            'loss_scale': args.loss_scale, 'patience': args.patience, 'swa': args.swa,
            'step_loss': args.step_loss, 'mixup': args.mixup}
