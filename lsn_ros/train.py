"""Training: one loop for every :class:`~lsn_ros.snn.base.TactileModel`, from bags or any
torch ``Dataset`` yielding ``(x (L, C, T), y)``.

Python API (see docs/interfaces.md):

* :func:`fit` ``(model, train_ds, *, val_ds=None, test_ds=None, ...) -> History`` trains
  in place with the model's ``TRAIN_DEFAULTS`` recipe (overridable), seedable,
  deterministic on CPU, resumable (:class:`History` ``.train_state()`` / ``resume=``),
  data-parallel under ``torchrun`` (DDP, gloo on CPU, nccl on CUDA).
* :func:`train_from_bags` ``(bags, *, model, out, task='objects', ...) -> Path`` bins the
  bags (``lsn_ros.data.dataset.BagDataset``), trains and writes a self-describing
  checkpoint (:mod:`lsn_ros.checkpoint`).

CLI: ``lsn-ros train --bags BAG... --task objects|slip --model NAME --checkpoint CKPT``
(``--out``: the same), or ``--config recipe.yaml`` (``--print-config`` writes one;
:mod:`lsn_ros.cliconfig`), ``--log-dir DIR`` for ``metrics.csv`` and the curves
(:mod:`lsn_ros.runlog`); the same arguments under
``torchrun --nproc_per_node N -m lsn_ros.train ...``.

Recipes (``TRAIN_DEFAULTS`` keys): ``optimizer`` (``adam`` | ``adamw`` | ``rmsprop`` |
``sgd``), ``lr``, ``weight_decay`` (the L2 term for RMSProp), ``amsgrad``, ``momentum``,
``batch_size``, ``epochs``, ``lr_step`` / ``lr_gamma`` (StepLR: ×gamma every step epochs;
``lr_step`` 0 = constant), ``grad_clip`` (max grad norm, 0 = none), ``precision``
(``fp32`` | ``bf16`` mixed precision for the training passes and the per-epoch test log;
validation and the final evaluation stay fp32; ``auto`` = bf16 where the device computes
it natively, else fp32: :func:`lsn_ros.recipe.choose_precision`),
``spike_drop`` / ``time_shift`` (training-time augmentation, :func:`lsn_ros.recipe.augment`;
0 = off). The recipe code lives in :mod:`lsn_ros.recipe`, the dataset helpers in
:mod:`lsn_ros.datasets`; this module holds the epoch loop and ``lsn-ros train``.

Generalisation levers (all off by default, each ``lsn-ros train`` / ``crossval``
flag of the same name): ``dropout`` p on the hidden spikes (models with a
``hidden_dropout`` attribute: the LIF-GNN and SRM families), ``label_smoothing`` ε of the
MSE targets (LIF-GNN family), ``ema`` decay β (an exponential moving average of the
weights, updated after every step, is what validation / test logging and the final model
use), ``loss_scale`` (SRM family: ``'paper'`` eq. 17/18 batch mean, ``'slayer'`` SLAYER's
numSpikes, :func:`lsn_ros.snn.losses.slayer_spike_count_loss`), ``step_loss`` (LIF-GNN
family: ``'window'`` eq. 19, ``'steps'`` eq. 19 at every time step, averaged: temporal
efficient training, :meth:`lsn_ros.snn.lif_gnn.LIFGNN.loss`), ``patience`` (with
``select='val'``: stop after this many epochs without a strictly better validation
accuracy; the kept weights are still the best-val epoch's, latest among ties; 0 = off),
``swa`` N (stochastic weight averaging, :func:`lsn_ros.recipe.swa_update`: the final
weights are the uniform mean of the weights after each of the last N epochs; validation
logs that mean, and beside it the live weights and their snapshot ensemble; not with
``ema``; 0 = off), ``mixup`` α (time-block CutMix of the batch's spike trains,
:func:`lsn_ros.recipe.time_cutmix`, the loss mixed in the kept shares; the logged
train accuracy counts each sample's own label; 0 = off).
They live in the recipe, so the checkpoint's provenance and resume state carry them.

Distributed equivalence: the global batch is ``batch_size`` whatever the number of
processes; each rank takes a share of every batch and scales its (batch-mean) loss by its
share, so the averaged DDP gradient equals the single-process gradient of the same batch.
"""
from __future__ import annotations

import argparse
import copy
from dataclasses import dataclass, field
import functools
import math
import os
from pathlib import Path
import sys
import time
from typing import Any, Callable, Sequence, TYPE_CHECKING

import torch
from torch import Tensor
import torch.distributed as dist

from .datasets import (TASK_DEFAULTS, TensorSet, as_tensor_set, binning_for, build_for,
                       bag_flags, carve_validation, dataset_meta, load_tactilesgnet,
                       open_bags, merge_time_bins, merged_binning)
from .distributed import DistInfo, dist_info, init_distributed, resolve_device
from .provenance import bag_hash, provenance
from .runlog import plot_curves, write_metrics_csv
from .recipe import (LoopOptions, Swapped, add_recipe_flags, apply_train_options, augment,
                     autocast, ema_update, loop_options, make_optimizer, make_scheduler,
                     recipe_flags, resolve_precision, resolve_recipe, swa_update,
                     time_cutmix)
from .snn.base import TactileModel

if TYPE_CHECKING:
    from .data.binning import BinningConfig
    from .data.layout import SensorLayout


# --------------------------------------------------------------------------- loop
@dataclass
class History:
    """What :func:`fit` did, epoch by epoch.

    Attributes:
        epochs: one dict per epoch: ``epoch`` (1-based), ``loss``, ``train_acc``, ``lr``,
            ``time_s`` and, when given, ``val_acc`` / ``test_acc``.
        recipe: the training recipe used.
        seed: the seed.
        best_val_epoch: epoch whose weights were kept when ``select='val'``.
        selected: ``'final'`` or ``'val'``.
        wall_time_s: total training time (all invocations, for resumed runs).
        completed: False if the run stopped early (``stop_after``) and can be resumed.
        precision_choice: the training precision and why
            (:meth:`lsn_ros.recipe.PrecisionChoice.to_dict`).
    """

    epochs: list[dict[str, Any]] = field(default_factory=list)
    recipe: dict[str, Any] = field(default_factory=dict)
    seed: int = 0
    best_val_epoch: int | None = None
    selected: str = 'final'
    wall_time_s: float = 0.0
    completed: bool = False
    precision_choice: dict[str, Any] | None = None
    _state: dict[str, Any] | None = field(default=None, repr=False)

    def to_dict(self) -> dict[str, Any]:
        return {'epochs': self.epochs, 'recipe': self.recipe, 'seed': self.seed,
                'best_val_epoch': self.best_val_epoch, 'selected': self.selected,
                'wall_time_s': self.wall_time_s, 'completed': self.completed,
                'precision_choice': self.precision_choice}

    def last(self, key: str) -> Any:
        return self.epochs[-1].get(key) if self.epochs else None

    def best(self, key: str) -> float | None:
        vals = [e[key] for e in self.epochs if e.get(key) is not None]
        return max(vals) if vals else None

    def train_state(self) -> dict[str, Any] | None:
        """Resume state at the end of the last finished epoch (see :func:`fit` ``resume``)."""
        return self._state


def _unwrap(model: torch.nn.Module) -> TactileModel:
    return model.module if hasattr(model, 'module') else model


def _epoch_permutation(n: int, seed: int, epoch: int) -> Tensor:
    """Shuffle order of epoch ``epoch``; a pure function of (seed, epoch), so a resumed
    run draws exactly the orders an uninterrupted run would."""
    g = torch.Generator().manual_seed((int(seed) * 1_000_003 + int(epoch)) % (2 ** 63))
    return torch.randperm(n, generator=g)


@torch.no_grad()
def predict_tensor_set(model: TactileModel, ds: TensorSet, *, batch_size: int | None = None,
                       device: torch.device | str = 'cpu',
                       info: DistInfo | None = None) -> tuple[int, int]:
    """``(correct, total)`` of ``model`` on ``ds`` (sharded over ranks under DDP), in
    passes of ``batch_size`` samples (default: the model's ``EVAL_BATCH_SIZE``)."""
    info = info or DistInfo()
    core = _unwrap(model)
    batch_size = batch_size or core.EVAL_BATCH_SIZE
    was_training = core.training
    core.eval()
    idx = torch.arange(len(ds))[info.rank::info.world]
    correct = 0
    for s in range(0, len(idx), batch_size):
        b = idx[s:s + batch_size]
        x = ds.x[b].to(device=device, dtype=torch.float32)
        pred = core(x).scores.argmax(-1).cpu()
        correct += int((pred == ds.y[b]).sum())
    core.train(was_training)
    counts = torch.tensor([correct, len(idx)], dtype=torch.float64)
    if info.enabled:
        dist.all_reduce(counts)
    return int(counts[0]), int(counts[1])


def accuracy(model: TactileModel, ds: torch.utils.data.Dataset, *,
             batch_size: int | None = None,
             device: torch.device | str = 'cpu') -> float:
    """Fraction of ``ds`` that ``model`` classifies correctly."""
    c, n = predict_tensor_set(model, as_tensor_set(ds), batch_size=batch_size,
                              device=device, info=dist_info())
    return c / max(n, 1)


def _rng_state() -> dict[str, Any]:
    st = {'torch': torch.get_rng_state()}
    if torch.cuda.is_available():
        st['cuda'] = torch.cuda.get_rng_state_all()
    return st


def _set_rng_state(st: dict[str, Any]) -> None:
    torch.set_rng_state(st['torch'])
    if 'cuda' in st and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(st['cuda'])


def _probe_unused(model: TactileModel, ds: TensorSet, device: torch.device) -> bool:
    """True if some trainable parameter gets no gradient (DDP then needs
    ``find_unused_parameters``). Runs on a copy under a forked RNG: no side effects."""
    probe = copy.deepcopy(model)
    with torch.random.fork_rng(devices=[]):
        x = ds.x[:2].to(device=device, dtype=torch.float32)
        probe.loss(probe(x), ds.y[:2].to(device)).backward()
    return any(p.requires_grad and p.grad is None for p in probe.parameters())


@functools.cache
def keep_freed_memory() -> bool:
    """Let glibc keep the memory a training step frees, for the next step (once per
    process; Linux / glibc only; ``LSN_ROS_KEEP_MEMORY=0`` leaves malloc as it is).

    A CPU training step allocates and frees tensors of 10-30 MB (a layer's currents,
    potentials and spikes over all steps). glibc serves those with fresh ``mmap`` pages
    and trims them back, so every step pays ~15 k page faults; with the mmap threshold at
    32 MB (glibc's ceiling) and no trimming, they are reused, without the page faults.
    The process keeps its peak heap until it exits, which a training process reaches
    every step anyway.

    Returns:
        True when the settings were applied (now or earlier in this process).
    """
    ok = False
    if (sys.platform.startswith('linux') and os.environ.get('LSN_ROS_KEEP_MEMORY', '1')
            .strip().lower() not in ('0', 'false', 'no', 'off')):
        import ctypes
        import platform
        if platform.libc_ver()[0] == 'glibc':
            try:
                libc = ctypes.CDLL('libc.so.6')
                m_trim_threshold, m_mmap_threshold = -1, -3
                ok = bool(libc.mallopt(m_mmap_threshold, 32 << 20)) and \
                    bool(libc.mallopt(m_trim_threshold, 1 << 30))
            except (OSError, AttributeError):
                ok = False
    return ok


def fit(model: TactileModel, train_ds: torch.utils.data.Dataset, *,
        val_ds: torch.utils.data.Dataset | None = None,
        test_ds: torch.utils.data.Dataset | None = None,
        epochs: int | None = None, batch_size: int | None = None, lr: float | None = None,
        recipe: dict[str, Any] | None = None, seed: int = 0,
        device: str | torch.device | None = 'cpu', select: str = 'final',
        progress: bool = False, resume: dict[str, Any] | None = None,
        stop_after: int | None = None,
        on_epoch_end: Callable[[History], None] | None = None,
        eval_batch_size: int | None = None, deterministic: bool = True,
        log: Any = None) -> History:
    """Train ``model`` in place.

    Args:
        model: any :class:`TactileModel` (freshly built: seed before building it for a
            reproducible initialisation, as :func:`train_from_bags` does).
        train_ds: ``(x (L, C, T), y)`` samples; materialised once (:func:`as_tensor_set`).
        val_ds: optional validation set (carved out of the training data); its accuracy
            is logged each epoch and, with ``select='val'``, picks the returned weights.
        test_ds: optional test set, only *logged* per epoch (``test_acc``) for the paper's
            optimistic best-epoch number; never used for any decision.
        epochs, batch_size, lr: shortcuts overriding the recipe.
        recipe: overrides of the model's ``TRAIN_DEFAULTS`` (see module docstring).
        seed: seeds the shuffle order (a pure function of seed and epoch) and, on entry,
            the global torch RNG (dropout, surrogate noise).
        device: ``'cpu'``, ``'cuda'``, ``'cuda:1'`` or ``'auto'``.
        select: ``'final'`` keeps the last epoch's weights; ``'val'`` the weights of the
            epoch with the best ``val_acc`` (latest among ties).
        progress: show a tqdm bar with loss / accuracy (rank 0 only).
        resume: a ``History.train_state()`` (e.g. from a checkpoint's ``train_state``):
            continue that run; the result equals an uninterrupted run.
        stop_after: stop after this many epochs *in this call* (simulates/plans an
            interruption; ``History.completed`` is then False).
        on_epoch_end: called with the history after every epoch (e.g. to save a
            resumable checkpoint from ``history.train_state()``).
        eval_batch_size: batch size for the accuracy passes (default: the model's
            ``EVAL_BATCH_SIZE``).
        deterministic: ``torch.use_deterministic_algorithms(True)`` on CPU.
        log: a text stream (e.g. ``sys.stderr``) for the one line saying which precision
            the training passes run in and why (rank 0; None = silent).

    Returns:
        :class:`History` (``precision_choice``: the recipe's ``'auto'`` precision resolved
        by :func:`lsn_ros.recipe.choose_precision` for ``device``).

    Raises:
        ValueError: bad recipe, empty or mis-shaped data, ``select='val'`` without
            ``val_ds``, or a ``resume`` state from another model/recipe.
    """
    if select not in ('final', 'val'):
        raise ValueError("select must be 'final' or 'val'")
    if select == 'val' and val_ds is None:
        raise ValueError("select='val' needs a val_ds (carve it out of the training data)")
    info = dist_info()
    dev = resolve_device(None if device is None else str(device), info)
    overrides = dict(recipe or {})
    overrides.update({k: v for k, v in (('epochs', epochs), ('batch_size', batch_size),
                                        ('lr', lr)) if v is not None})
    rec, choice = resolve_precision(resolve_recipe(model, overrides), dev)
    if log is not None and info.main:
        print(f'precision {choice.precision}: {choice.reason}', file=log, flush=True)
    loop = _Loop(opts=loop_options(rec, select), recipe=rec, seed=seed, select=select,
                 device=dev, info=info, eval_batch_size=eval_batch_size,
                 precision_choice=choice.to_dict())
    apply_train_options(_unwrap(model), rec)
    if deterministic and dev.type == 'cpu':
        torch.use_deterministic_algorithms(True, warn_only=True)
    if dev.type == 'cpu':
        keep_freed_memory()
    tr = as_tensor_set(train_ds)
    va = as_tensor_set(val_ds) if val_ds is not None else None
    te = as_tensor_set(test_ds) if test_ds is not None else None
    model.check_input(tr.x[:1].float())
    _check_prefix_labels(_unwrap(model), rec, tr)

    state = _new_state(model, loop)
    if resume is not None:
        _restore(state, resume, loop)
    state.net = _parallel(model, tr, loop)
    bar = _progress_bar(state, loop, len(tr)) if progress and info.main else None
    # denormal floats (below 1.2e-38) flushed to zero while training on CPU: a trained SRM
    # model's refractory states decay through the denormal range after every spike, and
    # each such operation costs ~100 cycles, which dominates its training step. Values
    # that small change nothing a threshold or a gradient step can see.
    flushed = loop.device.type == 'cpu' and torch.set_flush_denormal(True)
    try:
        for n_done, epoch in enumerate(range(state.start_epoch, loop.opts.epochs)):
            if stop_after is not None and n_done >= stop_after:
                break
            stop = _one_epoch(state, loop, epoch, tr, va, te, bar)
            if on_epoch_end is not None:
                on_epoch_end(state.hist)
            if stop:
                break
    finally:
        if flushed:
            torch.set_flush_denormal(False)
    if bar is not None:
        bar.close()
    _finish(state, loop)
    return state.hist


@dataclass(frozen=True)
class _Loop:
    """What stays fixed during one :func:`fit` call."""

    opts: LoopOptions
    recipe: dict[str, Any]
    seed: int
    select: str
    device: torch.device
    info: DistInfo
    eval_batch_size: int | None
    precision_choice: dict[str, Any] | None = None


@dataclass
class _FitState:
    """What changes during one :func:`fit` call; a resume state restores all of it."""

    model: TactileModel
    opt: torch.optim.Optimizer
    sched: Any
    hist: History
    net: torch.nn.Module | None = None  # the model, or its DDP wrapper
    ema: dict[str, Tensor] | None = None
    swa: dict[str, Tensor] | None = None  # the weight mean of the averaged epochs so far
    swa_n: int = 0
    snap_scores: Tensor | None = None  # the sum of their validation scores (this shard)
    best_state: dict[str, Tensor] | None = None
    best_val: float = -1.0
    start_epoch: int = 0
    improved: tuple[float, int] = (-1.0, 0)  # (best val_acc, its first epoch): patience


def _new_state(model: TactileModel, loop: _Loop) -> _FitState:
    """Seed, move the model to its device, build the optimiser, schedule and EMA copy."""
    torch.manual_seed(loop.seed)
    model.to(loop.device).train()
    opt = make_optimizer([p for p in model.parameters() if p.requires_grad], loop.recipe)
    state = _FitState(model=model, opt=opt, sched=make_scheduler(opt, loop.recipe),
                      hist=History(recipe=loop.recipe, seed=loop.seed, selected=loop.select,
                                   precision_choice=loop.precision_choice))
    if loop.opts.ema:
        state.ema = {k: v.detach().clone() for k, v in model.state_dict().items()}
    return state


def _restore(state: _FitState, resume: dict[str, Any], loop: _Loop) -> None:
    """Continue an interrupted run from its ``History.train_state()``."""
    if resume.get('model_config') != _unwrap(state.model).config:
        raise ValueError('resume state belongs to another model configuration '
                         f"({resume.get('model_config', {}).get('name')!r}); start a "
                         'new run or resume with the same --model and options')
    if resume.get('recipe') != loop.recipe or resume.get('seed') != loop.seed:
        raise ValueError('resume state was made with another recipe/seed '
                         f"({resume.get('recipe')}, seed {resume.get('seed')}); resume "
                         'with the same options as the interrupted run')
    state.model.load_state_dict(resume['model'])
    state.opt.load_state_dict(resume['optimizer'])
    state.sched.load_state_dict(resume['scheduler'])
    _set_rng_state(resume['rng'])
    state.start_epoch = int(resume['epoch'])
    state.hist.epochs = list(resume['history'])
    state.hist.best_val_epoch = resume.get('best_val_epoch')
    state.hist.wall_time_s = float(resume.get('wall_time_s', 0.0))
    state.best_state = resume.get('best_state')
    state.best_val = float(resume.get('best_val', -1.0))
    if state.ema is not None:
        state.ema = {k: v.to(loop.device) for k, v in resume['ema'].items()}
    if resume.get('swa') is not None:
        state.swa = {k: v.to(loop.device) for k, v in resume['swa'].items()}
    state.swa_n = int(resume.get('swa_n', 0))
    state.snap_scores = resume.get('snap_scores')
    state.improved = tuple(resume.get('improved', state.improved))


def _train_state(state: _FitState, loop: _Loop, epoch: int) -> dict[str, Any]:
    """The resume state after ``epoch`` finished epochs (``History.train_state()``)."""
    def cpu(sd: dict[str, Tensor]) -> dict[str, Tensor]:
        return {k: v.detach().cpu().clone() for k, v in sd.items()}
    return {
        'model_config': _unwrap(state.model).config, 'recipe': loop.recipe, 'seed': loop.seed,
        'epoch': epoch, 'model': cpu(state.model.state_dict()),
        'optimizer': state.opt.state_dict(), 'scheduler': state.sched.state_dict(),
        'rng': _rng_state(), 'history': list(state.hist.epochs),
        'best_val_epoch': state.hist.best_val_epoch, 'best_val': state.best_val,
        'best_state': state.best_state, 'wall_time_s': state.hist.wall_time_s,
        'select': loop.select, 'ema': cpu(state.ema) if state.ema is not None else None,
        'swa': cpu(state.swa) if state.swa is not None else None, 'swa_n': state.swa_n,
        'snap_scores': state.snap_scores, 'improved': list(state.improved)}


def _parallel(model: TactileModel, tr: TensorSet, loop: _Loop) -> torch.nn.Module:
    """The model, wrapped in DDP under torchrun (CPU threads shared among local ranks)."""
    info, dev = loop.info, loop.device
    if not info.enabled:
        return model
    from torch.nn.parallel import DistributedDataParallel as DDP
    if dev.type == 'cpu':
        torch.set_num_threads(max(1, (os.cpu_count() or 1) // max(1, int(
            os.environ.get('LOCAL_WORLD_SIZE', info.world)))))
    return DDP(model, device_ids=[dev.index] if dev.type == 'cuda' else None,
               find_unused_parameters=_probe_unused(model, tr, dev))


def _progress_bar(state: _FitState, loop: _Loop, n_samples: int) -> Any:
    from tqdm.auto import tqdm
    n_batches = math.ceil(n_samples / loop.opts.batch_size)
    return tqdm(total=(loop.opts.epochs - state.start_epoch) * n_batches,
                desc=f'train {_unwrap(state.model).name}', unit='batch', dynamic_ncols=True,
                mininterval=1.0, file=sys.stderr)


def _one_epoch(state: _FitState, loop: _Loop, epoch: int, tr: TensorSet, va: TensorSet | None,
               te: TensorSet | None, bar: Any) -> bool:
    """Train epoch ``epoch`` (0-based), step the schedule, validate / select, log the row
    and the resume state. Returns True when early stopping ends the run."""
    t0 = time.perf_counter()
    row = _train_epoch(state, loop, epoch, tr, bar)
    state.sched.step()
    if loop.opts.in_swa(epoch):
        state.swa = swa_update(state.swa, state.model, state.swa_n)
        state.swa_n += 1
    _validate(state, loop, epoch, row, va, te)
    row['time_s'] = time.perf_counter() - t0
    state.hist.wall_time_s += row['time_s']
    state.hist.epochs.append(row)
    state.hist._state = _train_state(state, loop, epoch + 1)
    patience = loop.opts.patience
    stop = bool(patience) and va is not None and epoch + 1 - state.improved[1] >= patience
    if stop:
        row['early_stop'] = True
    if bar is not None:
        msg = ' '.join(f'{k}={v:.4f}' for k, v in row.items()
                       if k.endswith('acc') or k == 'loss')
        bar.write(f'epoch {epoch + 1}/{loop.opts.epochs} {msg}', file=sys.stderr)
    return stop


def _check_prefix_labels(model: TactileModel, rec: dict[str, Any], tr: TensorSet) -> None:
    """``step_loss='prefix'`` takes its labels from ``tr.y_steps``; augmentations that move
    or mix bins would move them off their prefixes.

    Raises:
        ValueError: the prefix loss without per-prefix labels or with ``time_shift`` /
            ``mixup``.
    """
    if getattr(model, 'step_loss', 'window') != 'prefix':
        return
    if tr.y_steps is None:
        raise ValueError("step_loss 'prefix' needs the class after each prefix (a "
                         'TensorSet with y_steps, e.g. slip onset windows of '
                         'lsn_ros.default_models.onset_window_set(prefixes=...)); bags '
                         "have none: use step_loss 'window'")
    moved = [k for k in ('time_shift', 'mixup') if rec.get(k)]
    if moved:
        raise ValueError(f"step_loss 'prefix' labels fixed prefixes: turn off {moved} "
                         '(spike_drop is fine)')


def _train_epoch(state: _FitState, loop: _Loop, epoch: int, tr: TensorSet,
                 bar: Any) -> dict[str, Any]:
    """One pass over the shuffled training set; the row ``epoch, loss, train_acc, lr``."""
    model, info, dev, opts = state.model, loop.info, loop.device, loop.opts
    sum_loss = getattr(_unwrap(model), 'loss_reduction', 'mean') == 'sum'
    # the loss after each prefix takes tr.y_steps (fit checked they exist)
    per_prefix = getattr(_unwrap(model), 'step_loss', 'window') == 'prefix'
    model.train()
    perm = _epoch_permutation(len(tr), loop.seed, epoch)
    loss_sum = torch.zeros((), dtype=torch.float64)
    correct = torch.zeros((), dtype=torch.float64)
    seen = 0
    for s in range(0, len(perm), opts.batch_size):
        gb = perm[s:s + opts.batch_size]
        mine = gb[info.rank::info.world]
        # batch-mean losses: each rank's share of the global batch; batch-sum losses
        # (SLAYER): DDP's gradient average undone by the world size
        weight = float(info.world) if sum_loss else len(mine) * info.world / len(gb)
        if len(mine) == 0:  # fewer samples than ranks in this batch: join with 0 weight
            mine, weight = gb[:1], 0.0
        x = tr.x[mine].to(device=dev, dtype=torch.float32)
        y = tr.y[mine].to(dev)
        mix = None
        if opts.spike_drop or opts.time_shift or opts.mixup:
            # a pure function of (seed, epoch, batch): resumed runs draw the same
            g = torch.Generator().manual_seed(
                (int(loop.seed) * 1_000_003 + epoch * 10_007 + s + 7 * info.rank) % (2 ** 63))
            if opts.spike_drop or opts.time_shift:
                x = augment(x, **opts.augment, generator=g)
            if opts.mixup:
                x, partner, lam = time_cutmix(x, alpha=opts.mixup, generator=g)
                mix = (y[partner.to(dev)], lam)
        target = tr.y_steps[mine].to(dev) if per_prefix else y
        out, loss = _train_step(state, loop, epoch, x, target, weight, mix)
        if weight > 0:
            loss_sum += loss.detach().double().cpu() * (1 if sum_loss else len(mine))
            correct += (out.scores.detach().argmax(-1) == y).sum().double().cpu()
            seen += len(mine)
        if bar is not None:
            bar.update(1)
            bar.set_postfix(epoch=epoch + 1, loss=f'{loss.item():.4f}',
                            acc=f'{float(correct) / max(seen, 1):.3f}', refresh=False)
    stats = torch.stack([loss_sum, correct, torch.tensor(float(seen), dtype=torch.float64)])
    if info.enabled:
        dist.all_reduce(stats)
    return {'epoch': epoch + 1, 'loss': float(stats[0] / max(stats[2], 1)),
            'train_acc': float(stats[1] / max(stats[2], 1)),
            'lr': float(state.opt.param_groups[0]['lr'])}


def _train_step(state: _FitState, loop: _Loop, epoch: int, x: Tensor, y: Tensor,
                weight: float, mix: tuple[Tensor, float] | None = None
                ) -> tuple[Any, Tensor]:
    """Forward, backward (loss × this rank's ``weight``), clip, optimiser step, EMA.
    With ``mix = (y_partner, lam)`` (mixup) the loss is ``lam·L(y) + (1 - lam)·L(y_partner)``."""
    with autocast(loop.device, loop.opts.precision):
        out = state.net(x)
        loss = _unwrap(state.model).loss(out, y).float()
        if mix is not None:
            loss = mix[1] * loss + (1.0 - mix[1]) * _unwrap(state.model).loss(out, mix[0]).float()
    if not torch.isfinite(loss):
        raise FloatingPointError(f'epoch {epoch + 1}: loss became {loss.item()}; '
                                 'lower --lr or check the input binning')
    state.opt.zero_grad(set_to_none=True)
    (loss * weight).backward()
    if loop.recipe.get('grad_clip'):
        torch.nn.utils.clip_grad_norm_(state.model.parameters(), float(loop.recipe['grad_clip']))
    state.opt.step()
    if state.ema is not None:
        ema_update(state.ema, state.model, loop.opts.ema)
    return out, loss


def _validate(state: _FitState, loop: _Loop, epoch: int, row: dict[str, Any],
              va: TensorSet | None, te: TensorSet | None) -> None:
    """Validation / test accuracy of the evaluated weights (the EMA, the SWA mean once it
    has started, else the live weights) into ``row``; with ``select='val'`` keep the
    weights of the best validation epoch (latest among ties). In the averaged epochs of
    ``swa`` the row also logs ``val_acc_live`` (the live weights, what the run without
    averaging would log) and ``val_acc_snapshots`` (the mean of the live weights' scores
    over the averaged epochs so far: a snapshot ensemble along the same schedule)."""
    evaluated = state.ema if state.ema is not None else state.swa

    def acc(ds: TensorSet, precision: str = 'fp32') -> float:
        with Swapped(state.model, evaluated), autocast(loop.device, precision):
            c, n = predict_tensor_set(state.model, ds, batch_size=loop.eval_batch_size,
                                      device=loop.device, info=loop.info)
        return c / max(n, 1)
    if va is not None:
        row['val_acc'] = acc(va)
        if loop.opts.in_swa(epoch):
            row.update(_snapshot_accuracies(state, loop, va))
        if row['val_acc'] > state.improved[0]:
            state.improved = (row['val_acc'], epoch + 1)
        if loop.select == 'val' and row['val_acc'] >= state.best_val:
            state.best_val = row['val_acc']
            state.hist.best_val_epoch = epoch + 1
            weights = evaluated if evaluated is not None else state.model.state_dict()
            state.best_state = {k: v.detach().cpu().clone() for k, v in weights.items()}
    if te is not None:
        # only logged, never a decision: at the training passes' precision (bf16 is the
        # faster pass for Hybrid_LIF_GNN on a CPU with bf16 matmul units); validation,
        # which picks weights, and the final evaluation stay fp32
        row['test_acc'] = acc(te, loop.opts.precision)


def _snapshot_accuracies(state: _FitState, loop: _Loop, va: TensorSet) -> dict[str, float]:
    """``val_acc_live`` and ``val_acc_snapshots`` of an averaged epoch (fp32 passes; the
    scores are summed over this rank's shard, the counts over all ranks)."""
    core, info = _unwrap(state.model), loop.info
    batch = loop.eval_batch_size or core.EVAL_BATCH_SIZE
    idx = torch.arange(len(va))[info.rank::info.world]
    was_training = core.training
    core.eval()
    with torch.no_grad():
        scores = torch.cat([core(va.x[idx[s:s + batch]].to(
            device=loop.device, dtype=torch.float32)).scores.float().cpu()
            for s in range(0, len(idx), batch)]) if len(idx) else torch.zeros(0, 1)
    core.train(was_training)
    state.snap_scores = scores if state.snap_scores is None else state.snap_scores + scores
    y = va.y[idx]
    counts = torch.tensor([float((scores.argmax(-1) == y).sum()),
                           float((state.snap_scores.argmax(-1) == y).sum()),
                           float(len(idx))], dtype=torch.float64)
    if info.enabled:
        dist.all_reduce(counts)
    n = max(float(counts[2]), 1.0)
    return {'val_acc_live': float(counts[0]) / n, 'val_acc_snapshots': float(counts[1]) / n}


def _finish(state: _FitState, loop: _Loop) -> None:
    """Mark the history complete (all epochs, or an early stop) and load the kept weights:
    the best validation epoch's (``select='val'``), else the EMA or the SWA mean, else the
    last."""
    hist, model = state.hist, state.model
    hist.completed = len(hist.epochs) >= loop.opts.epochs or bool(
        hist.epochs and hist.epochs[-1].get('early_stop'))
    if hist.completed and loop.select == 'val' and state.best_state is not None:
        model.load_state_dict(state.best_state)
    elif hist.completed and state.ema is not None:
        model.load_state_dict(state.ema)
    elif hist.completed and state.swa is not None:
        model.load_state_dict(state.swa)
    model.eval()


def train_from_bags(bags: Sequence[str | os.PathLike], *, model: str, out: str | os.PathLike,
                    task: str = 'objects', binning: BinningConfig | None = None,
                    topic: str | None = None,
                    model_kwargs: dict[str, Any] | None = None, seed: int = 0,
                    epochs: int | None = None, batch_size: int | None = None,
                    lr: float | None = None, recipe: dict[str, Any] | None = None,
                    val_frac: float = 0.0, device: str | None = 'cpu',
                    progress: bool = False, resume: bool = False,
                    stop_after: int | None = None, cache_dir: str | None = None,
                    dataset: Any = None, layout: SensorLayout | None = None,
                    bag_options: dict[str, Any] | None = None,
                    log_dir: str | os.PathLike | None = None, log: Any = None) -> Path:
    """Train registry model ``model`` on ``bags`` and write checkpoint ``out``.

    A resumable state (``<out>.state``: the checkpoint plus optimizer / scheduler / RNG /
    epoch) is written atomically after every epoch and removed when the run completes;
    ``resume=True`` continues from it and ends with the same weights an uninterrupted
    run would have.

    Args:
        bags: rosbag2 bags (folders or files) with labelled grasp windows.
        model: registry name (``lsn_ros.snn.registry.model_names()``).
        out: checkpoint path.
        task: ``'objects'`` or ``'slip'`` (binning defaults: 20 ms / 1 ms bins).
        binning: explicit ``BinningConfig`` (else the task defaults).
        topic: event topic in the bags (else the dataset's default).
        model_kwargs: model hyper-parameters (e.g. ``{'fusion': 'mean'}``).
        seed: seeds model initialisation and shuffling.
        epochs, batch_size, lr, recipe: overrides of the model's ``TRAIN_DEFAULTS``.
        val_frac: hold out this stratified fraction of the bags' samples as a validation
            split and keep the weights of the best validation epoch (0 = final weights).
        device: ``'cpu'``, ``'cuda'`` or ``'auto'``.
        progress: tqdm progress bar.
        resume: continue from ``<out>.state``.
        stop_after: train at most this many epochs in this call (then resume later).
        cache_dir: binning cache of the dataset.
        dataset: an already opened dataset to use instead of ``bags`` (tests, converters).
        layout: the sensor's ``SensorLayout`` (``--layout``; default: the bags' stored
            one); stored in the checkpoint, graph models build their graph from it.
        bag_options: more ``open_bags`` keywords (``label_topic``, ``max_window_s``,
            ``skip_out_of_range``; ``lsn_ros.datasets.bag_flags``).
        log_dir: write ``metrics.csv`` after every epoch and ``curves.png`` at the end
            here (:mod:`lsn_ros.runlog`; rank 0).
        log: a text stream for the precision line (:func:`fit` ``log``).

    Returns:
        ``out`` (written by rank 0; other ranks return it too once training is done).
    """
    from .checkpoint import save_checkpoint
    if device in (None, 'auto'):
        device = 'cuda' if torch.cuda.is_available() else 'cpu'
    info = init_distributed(device)
    out = Path(out)
    state_path = out.with_name(out.name + '.state')
    ds = dataset
    if ds is None:
        ds = _open_training_bags(bags, info, task=task, binning=binning, topic=topic,
                                 cache_dir=cache_dir, layout=layout,
                                 bag_options=bag_options)
    meta = dataset_meta(ds)
    full = as_tensor_set(ds)
    train_set, val_set = full, None
    if val_frac > 0:
        tr_idx, va_idx = carve_validation(full.labels, val_frac, seed)
        train_set, val_set = full.subset(tr_idx), full.subset(va_idx)
    net = build_for(model, full, model_kwargs, seed)
    resume_raw = _read_resume(out, state_path) if resume else None
    resume_state = resume_raw['train_state'] if resume_raw is not None else None

    sources = _training_sources(meta, bags, resume_raw, state_path, main=info.main)

    def save(path: Path, hist: History, train_state: dict[str, Any] | None) -> None:
        if not info.main:
            return
        save_checkpoint(path, model=net, classes=meta['classes'], binning=meta['binning'],
                        layout=meta['layout'],
                        provenance=provenance(sources=sources, seed=seed, recipe=hist.recipe,
                                              history=hist, extra={
                                                  'task': task, 'val_frac': val_frac,
                                                  'precision_choice': hist.precision_choice}),
                        train_state=train_state)

    if getattr(net, 'CLOSED_FORM', False):  # the linear anchor: L-BFGS, no epoch loop
        _fit_closed_form(full, meta, out, sources=sources, seed=seed, val_frac=val_frac,
                         task=task, main=info.main)
        return out

    def epoch_end(h: History) -> None:
        save(state_path, h, h.train_state())
        if log_dir is not None and info.main:
            write_metrics_csv(h.epochs, Path(log_dir) / 'metrics.csv')

    hist = fit(net, train_set, val_ds=val_set, epochs=epochs, batch_size=batch_size, lr=lr,
               recipe=recipe, seed=seed, device=device,
               select='val' if val_set is not None else 'final', progress=progress,
               resume=resume_state, stop_after=stop_after, on_epoch_end=epoch_end, log=log)
    if log_dir is not None and info.main and hist.epochs:
        plot_curves(hist.epochs, Path(log_dir) / 'curves.png',
                    title=f'{model} ({hist.recipe.get("precision") or "fp32"})')
    if hist.completed:
        save(out, hist, None)
        if info.main and state_path.exists():
            state_path.unlink()
    if info.enabled:
        dist.barrier()
    return out


def _open_training_bags(bags: Sequence[str | os.PathLike], info: Any, *,
                        bag_options: dict[str, Any] | None, **kw: Any) -> Any:
    """``open_bags(bags, **kw, **bag_options)``; in a distributed run rank 0 opens (bins
    and fills the cache) first and the other ranks then read the same tensors (one
    barrier each side)."""
    if info.enabled and not info.main:
        dist.barrier()
    ds = open_bags(bags, **kw, **(bag_options or {}))
    if info.enabled and info.main:
        dist.barrier()
    return ds


def _training_sources(meta: dict[str, Any], bags: Sequence[str | os.PathLike],
                      resume_raw: dict[str, Any] | None, state_path: Path, *, main: bool
                      ) -> list[dict[str, Any]]:
    """The provenance sources of a training run: the dataset's own, else ``bags`` with
    their hashes. Resuming (``resume_raw``: the raw ``<out>.state``), they must be the
    same bags, unchanged, as when the run started; rank 0 (``main``) then removes
    stale temporary files of ``state_path``.

    Raises:
        BagChanged: (:func:`~lsn_ros.checkpoint.verify_sources`) the bags differ from
            the interrupted run's.
    """
    sources = meta['sources'] if meta['sources'] is not None else [
        {'path': str(b), 'sha256': bag_hash(b)} for b in bags]
    if resume_raw is not None:
        from .checkpoint import clean_stale_temps, verify_sources
        verify_sources(resume_raw.get('provenance'), sources, state_path, same_set=True,
                       advice='resume with the bags the run started on, or train again '
                              'without --resume')
        if main:
            clean_stale_temps(state_path)
    return sources


def _read_resume(out: Path, state_path: Path) -> dict[str, Any]:
    """The raw ``<out>.state`` of an interrupted run (hashes checked by ``read_raw``)."""
    from .checkpoint import read_raw
    if not state_path.is_file():
        if out.is_file():
            raise ValueError(f'{out} is already complete (no {state_path.name} left '
                             'to resume); train again without --resume')
        raise ValueError(f'nothing to resume: {state_path} not found')
    raw = read_raw(state_path)  # hash of weights + optimiser state checked
    if raw.get('train_state') is None:
        raise ValueError(f'{state_path} holds no training state')
    return raw


def _fit_closed_form(full: TensorSet, meta: dict[str, Any], out: Path, *, sources: Any,
                     seed: int, val_frac: float, task: str, main: bool) -> None:
    """The linear anchor (:func:`lsn_ros.anchor.fit_anchor`, no epochs) into ``out``."""
    from .anchor import fit_anchor
    from .checkpoint import save_checkpoint
    net, af = fit_anchor(full, n_classes=len(meta['classes']),
                         val_frac=val_frac or 0.2, seed=seed)
    if main:
        save_checkpoint(out, model=net, classes=meta['classes'], binning=meta['binning'],
                        layout=meta['layout'],
                        provenance=provenance(sources=sources, seed=seed,
                                              recipe={'fit': 'closed-form L-BFGS'},
                                              history=None,
                                              extra={'task': task, 'anchor': af.to_dict()}))


# --------------------------------------------------------------------------- CLI
#: ``lsn-ros`` reads ``--config`` before parsing (:func:`lsn_ros.cliconfig.parse_with_config`)
CONFIG_FILE = True


def add_arguments(p: argparse.ArgumentParser) -> None:
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument('--bags', nargs='+', metavar='BAG',
                     help='rosbag2 bags (folders or .mcap/.db3 files) with labelled grasps')
    src.add_argument('--tactilesgnet', metavar='DIR',
                     help='train on a TactileSGNet release folder (sample_<i>_label_<k>.npy)'
                          ' instead of bags')
    p.add_argument('--task', choices=sorted(TASK_DEFAULTS), default='objects',
                   help='objects (20 ms bins) or slip (1 ms bins); sets binning defaults')
    p.add_argument('--model', required=True,
                   help='registry name, e.g. hybrid_lif_gnn, hybrid_srm_fc, logreg')
    p.add_argument('--checkpoint', '--out', dest='checkpoint', required=True, metavar='CKPT',
                   help='checkpoint to write (--out: the same)')
    p.add_argument('--model-arg', action='append', default=[], metavar='KEY=VALUE',
                   help='model hyper-parameter (value parsed as JSON if possible); repeat')
    p.add_argument('--topic', default=None,
                   help="event topic in the bags (default: the bags' event topic)")
    from .datasets import add_bag_flags
    add_bag_flags(p)
    from .data.layout import LAYOUT_HELP
    p.add_argument('--layout', default=None, metavar='NAME|YAML',
                   help=LAYOUT_HELP + ' (default: the layout stored in the bags)')
    p.add_argument('--bin-duration', type=float, default=None, metavar='S',
                   help='bin duration in seconds (default: task default)')
    p.add_argument('--threshold', type=int, default=None,
                   help='a channel fires in a bin when its event count exceeds this '
                        '(default: task default)')
    p.add_argument('--n-bins', type=int, default=None, metavar='T',
                   help='bins per window (default: task default)')
    from .datasets import MERGE_BINS_HELP
    p.add_argument('--merge-bins', type=int, default=1, metavar='K', help=MERGE_BINS_HELP)
    add_training_flags(p)
    p.add_argument('--val-frac', type=float, default=0.0,
                   help='hold out a stratified validation split and keep the best-val '
                        'epoch (default 0: final weights)')
    add_run_flags(p, progress_default=True)
    p.add_argument('--resume', action='store_true',
                   help='continue an interrupted run from CKPT.state')
    p.add_argument('--stop-after', type=int, default=None, metavar='E',
                   help='train at most E epochs in this invocation (resume later)')
    p.add_argument('--cache-dir', default=None,
                   help='binning cache folder (default: no cache)')
    p.add_argument('--log-dir', default=None, metavar='DIR',
                   help='write metrics.csv (a row per epoch), curves.png and config.yaml '
                        'here')
    p.add_argument('--ensemble', type=int, default=1, metavar='K',
                   help='train K members (seeds SEED .. SEED+K-1, files CHECKPOINT stem '
                        '.member<i>) and write their seed ensemble (the mean of their '
                        'scores, one model to serve) as the checkpoint')
    from .cliconfig import add_config_flags
    add_config_flags(p, 'training')


def add_training_flags(p: argparse.ArgumentParser) -> None:
    """The recipe options of ``lsn-ros train`` and ``crossval`` (defaults: the model's
    ``TRAIN_DEFAULTS``; ``--print-config`` shows them resolved)."""
    dflt = "(default: the model's recipe)"
    p.add_argument('--epochs', type=int, default=None, help=f'training epochs {dflt}')
    p.add_argument('--batch-size', type=int, default=None,
                   help=f'global batch size (split over torchrun processes) {dflt}')
    p.add_argument('--lr', type=float, default=None, help=f'learning rate {dflt}')
    p.add_argument('--optimizer', default=None, choices=['adam', 'adamw', 'rmsprop', 'sgd'],
                   help=f'optimiser {dflt}')
    p.add_argument('--weight-decay', type=float, default=None,
                   help=f'L2 coefficient {dflt}')
    p.add_argument('--lr-step', type=int, default=None,
                   help=f'decay lr every N epochs, 0 = constant {dflt}')
    p.add_argument('--lr-gamma', type=float, default=None,
                   help=f'lr decay factor {dflt}')
    add_recipe_flags(p)
    p.add_argument('--seed', type=int, default=0,
                   help='seeds model initialisation, shuffling and augmentation')


def add_run_flags(p: argparse.ArgumentParser, *, progress_default: bool) -> None:
    """Where and how a run executes: ``--device``, ``--threads``, ``--progress`` /
    ``--no-progress``, ``--plugin`` (shared by ``train`` and ``crossval``)."""
    p.add_argument('--device', default='auto',
                   help='auto (CUDA when available, else CPU), cpu, cuda, cuda:N')
    p.add_argument('--threads', type=int, default=None,
                   help="torch CPU threads (default: torch's, one per core)")
    p.add_argument('--progress', action=argparse.BooleanOptionalAction,
                   default=progress_default, help='a progress bar with loss / accuracy')
    p.add_argument('--plugin', action='append', default=[], metavar='MODULE',
                   help='import MODULE first (registers your own @register models)')


def recipe_from_args(args: argparse.Namespace) -> dict[str, Any]:
    """The recipe overrides of :func:`add_training_flags` (``None`` = the model's)."""
    keys = ('epochs', 'batch_size', 'lr', 'optimizer', 'weight_decay', 'lr_step',
            'lr_gamma')
    return {**{k: getattr(args, k, None) for k in keys}, **recipe_flags(args)}


def print_config(args: argparse.Namespace, parser: argparse.ArgumentParser,
                 command: str) -> int:
    """``--print-config``: the effective options as YAML, the model's recipe defaults
    and the precision resolved, on stdout (0; 2 with a one-line error)."""
    from .cliconfig import config_dict, dump_config
    from .distributed import resolve_device
    header = [f'lsn-ros {command} options: lsn-ros {command} --config FILE; options on '
              'the command line override the file']
    resolved: dict[str, Any] = {}
    if getattr(args, 'model', None):
        try:
            import_plugins(args.plugin)
            from .snn.registry import model_class
            rec, choice = resolve_precision(
                resolve_recipe(model_class(args.model), recipe_from_args(args)),
                resolve_device(args.device))
        except ValueError as exc:
            print(f'lsn-ros {command}: error: {exc}', file=sys.stderr)
            return 2
        resolved = {**rec, 'precision': choice.precision}
        header.append(f'precision {choice.precision}: {choice.reason} (write precision: '
                      'auto to follow each machine)')
    print(dump_config(config_dict(parser, args, resolved), header=header), end='')
    return 0


def parse_model_args(items: Sequence[str]) -> dict[str, Any]:
    import json
    out: dict[str, Any] = {}
    for item in items:
        if '=' not in item:
            raise ValueError(f'--model-arg wants KEY=VALUE, got {item!r}')
        k, v = item.split('=', 1)
        try:
            out[k] = json.loads(v)
        except ValueError:
            out[k] = v
    return out


def import_plugins(names: Sequence[str]) -> None:
    """Import user modules whose ``@register`` models the registry should know."""
    import importlib
    for name in names:
        importlib.import_module(name)


def run(args: argparse.Namespace) -> int:
    if args.print_config:
        return print_config(args, build_parser(), 'train')
    if args.threads:
        torch.set_num_threads(args.threads)
    import_plugins(args.plugin)
    recipe = recipe_from_args(args)
    for k in ('epochs', 'batch_size', 'lr'):
        recipe.pop(k)  # train_from_bags takes them as arguments
    binning = None
    if any(v is not None for v in (args.bin_duration, args.threshold, args.n_bins)):
        binning = binning_for(args.task, bin_duration_s=args.bin_duration,
                              threshold=args.threshold, n_bins=args.n_bins)
    if args.log_dir and dist_info().main:
        write_config(args, build_parser(), args.log_dir, 'train')
    try:
        from .data.layout import resolve_layout
        layout = resolve_layout(args.layout)
        dataset = None
        merge = getattr(args, 'merge_bins', 1)
        if args.tactilesgnet:
            dataset = merge_time_bins(load_tactilesgnet(args.tactilesgnet, layout=layout),
                                      merge)
        elif merge > 1:  # threshold 0: binning at k·Δ is the merge (datasets.merge_time_bins)
            binning = merged_binning(binning or binning_for(args.task), merge)
        kw = dict(dataset=dataset, model=args.model, task=args.task, binning=binning,
                  topic=args.topic, model_kwargs=parse_model_args(args.model_arg),
                  epochs=args.epochs, batch_size=args.batch_size, lr=args.lr,
                  recipe=recipe, val_frac=args.val_frac, device=args.device,
                  progress=args.progress, resume=args.resume, stop_after=args.stop_after,
                  cache_dir=args.cache_dir, layout=layout, bag_options=bag_flags(args),
                  log_dir=args.log_dir, log=sys.stderr)
        if args.ensemble > 1:
            out = train_ensemble(args.bags or [], out=args.checkpoint, k=args.ensemble,
                                 seed=args.seed, **kw)
        else:
            out = train_from_bags(args.bags or [], out=args.checkpoint, seed=args.seed, **kw)
    except (ValueError, FileNotFoundError) as exc:
        print(f'lsn-ros train: error: {exc}', file=sys.stderr)
        return 2
    finally:
        if dist.is_available() and dist.is_initialized():
            dist.destroy_process_group()
    state = Path(str(out) + '.state')
    if dist_info().main:
        if state.exists():
            print(f'stopped early; resume with --resume ({state})')
        else:
            print(f'wrote {out}')
    return 0


def member_paths(out: str | os.PathLike, k: int) -> list[Path]:
    """The member checkpoints of ``train --ensemble k`` into ``out``:
    ``<stem>.member<i><suffix>`` beside it."""
    out = Path(out)
    return [out.with_name(f'{out.stem}.member{i}{out.suffix}') for i in range(k)]


def train_ensemble(bags: Sequence[str | os.PathLike], *, out: str | os.PathLike, k: int,
                   seed: int = 0, resume: bool = False, stop_after: int | None = None,
                   **kwargs: Any) -> Path:
    """Train ``k`` members with :func:`train_from_bags` (seeds ``seed .. seed+k-1``, into
    :func:`member_paths`) and write their ensemble to ``out``
    (:func:`lsn_ros.ensemble.combine_checkpoints`). With ``resume`` a member whose
    checkpoint is complete (no ``.state`` beside it) is kept, an interrupted one resumed.

    Returns:
        ``out``, or the first unfinished member's path when ``stop_after`` stopped it
        (its ``.state`` says so; resume with ``resume=True``).

    Raises:
        ValueError: ``k`` < 2, or as :func:`train_from_bags`.
    """
    from .ensemble import combine_checkpoints
    if k < 2:
        raise ValueError(f'an ensemble needs k >= 2 members, got {k}')
    paths = member_paths(out, k)
    for i, path in enumerate(paths):
        state = Path(str(path) + '.state')
        if resume and path.is_file() and not state.exists():
            continue                      # finished before the interruption
        train_from_bags(bags, out=path, seed=seed + i, resume=resume and state.exists(),
                        stop_after=stop_after, **kwargs)
        if state.exists():
            return path                   # stop_after: this member is not finished yet
    if dist_info().main:
        combine_checkpoints(paths, out)
    return Path(out)


def write_config(args: argparse.Namespace, parser: argparse.ArgumentParser,
                 folder: str | os.PathLike, command: str) -> Path:
    """``config.yaml`` of the run's effective options (``parser``'s) in ``folder``
    (``--log-dir``); ``--config`` reads it back."""
    from .cliconfig import config_dict, dump_config
    path = Path(folder) / 'config.yaml'
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(dump_config(config_dict(parser, args), header=[
        f'lsn-ros {command} options of this run: lsn-ros {command} --config {path.name}']))
    return path


def build_parser() -> argparse.ArgumentParser:
    """The ``lsn-ros train`` parser (also ``python -m lsn_ros.train`` under torchrun)."""
    from .cliconfig import DefaultsHelpFormatter
    parser = argparse.ArgumentParser(prog='lsn-ros train', description=__doc__.split('\n')[0],
                                     formatter_class=DefaultsHelpFormatter)
    add_arguments(parser)
    return parser


def main(argv: list[str] | None = None) -> int:
    from .cliconfig import parse_with_config
    return run(parse_with_config(build_parser(), argv))


if __name__ == '__main__':
    sys.exit(main())
