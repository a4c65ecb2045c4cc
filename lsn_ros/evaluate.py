"""Evaluate a checkpoint: accuracy, confusion matrix, timestep-wise accuracy.

Timestep-wise inference (Alg. 1 for Hybrid_SRM_FC, Alg. 2 for Hybrid_LIF_GNN) comes from
``model.timestep_scores(x)``: for t = 1..T the decision using only the first t bins, for
every branch (``O1'``/``O2'``, eqs. 15/16, or TSRM/LSRM), the hybrid and — where the model
defines it — the time-weighted hybrid (eq. 20 with ψ, eq. 21 with ζ).

Slip checkpoints on bags of episodes (``lsn-ros synth --task slip``; README "Bags") are
also judged as the node runs them: :func:`evaluate_slip_stream` replays each bag through
the streaming :class:`~lsn_ros.engine.SlipEngine` (decision policy included) and
:func:`slip_stream_metrics` scores the alarms from the true onsets: recall, false alarms
per stable window and per minute of stable grasp, onset -> alarm latency p50 / p99 in
sensor time, per kind (JSON key ``slip_stream``).

Python API: :func:`evaluate` ``(model, ds, *, classes=None, timesteps=True) -> dict`` and
:func:`save_plots`. CLI: ``lsn-ros eval --checkpoint CKPT --bags BAG... [--json OUT]
[--plots DIR]``. Bags are binned with the checkpoint's own binning; eval bags may hold a
subset of the checkpoint's classes (matched by name) but no class it does not know.
"""
from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
import sys
from typing import Any, Sequence, TYPE_CHECKING

import numpy as np
import torch

from .snn.base import TactileModel
from .datasets import TensorSet, as_tensor_set, bag_flags
from .runlog import save_figure
from .slip_metrics import _shifted_episode, bag_episodes, slip_stream_metrics  # noqa: F401

if TYPE_CHECKING:
    from .checkpoint import Checkpoint
    from .data.layout import SensorLayout


def remap_labels(ds: TensorSet, ckpt_classes: Sequence[str], path: str = 'checkpoint'
                 ) -> TensorSet:
    """Re-index ``ds`` labels from its own class list to the checkpoint's (by name).

    Raises:
        CheckpointMismatch: if ``ds`` has a class the checkpoint does not know.
    """
    from .checkpoint import CheckpointMismatch
    if ds.classes is None:
        return ds
    ckpt_classes = [str(c) for c in ckpt_classes]
    unknown = [c for c in ds.classes if str(c) not in ckpt_classes]
    if unknown:
        raise CheckpointMismatch(path, [('classes', f'{len(ckpt_classes)} classes',
                                         f'{len(ds.classes)} classes incl. unknown '
                                         f'{unknown[:8]}')],
                                 'Evaluate on bags labelled with the checkpoint\'s classes, '
                                 'or re-train on the new label set (lsn-ros train ...).')
    lut = torch.tensor([ckpt_classes.index(str(c)) for c in ds.classes], dtype=torch.long)
    return TensorSet(ds.x, lut[ds.y], classes=ckpt_classes, layout=ds.layout,
                     binning=ds.binning, sources=ds.sources)


@torch.no_grad()
def timestep_scores_at(model: TactileModel, x: torch.Tensor, ts: Sequence[int]
                       ) -> dict[str, torch.Tensor]:
    """Alg. 1/2 literally, at chosen times only: for each t in ``ts`` the decisions of
    the model on the first t bins (the rest zero-padded).

    Returns:
        name -> ``(len(ts), N, K)`` for every branch, ``'hybrid'`` and, where the model
        defines a running output, ``'time_weighted'`` (same names as
        ``model.timestep_scores``).
    """
    return model.timestep_scores_at(x, ts)


@torch.no_grad()
def tie_split_hits(scores: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    """Correct decisions in ``scores (T', N, K)`` per t, ties split evenly.

    Early in a window a spiking output is often tied over many classes (no output spike
    yet: all zero); ``argmax`` would hand every tie to class 0 and make an informative
    tie look wrong. A sample whose true class is among the ``k`` top-scoring classes
    counts ``1/k``: the expected accuracy of a uniformly random tie-break (equal to the
    argmax accuracy when there are no ties).

    Returns:
        ``(T',)`` float tensor of (fractional) hits summed over N.
    """
    top = scores.max(-1, keepdim=True).values
    tied = scores == top                                            # (T', N, K)
    hit_true = tied.gather(-1, y.view(1, -1, 1).expand(scores.shape[0], -1, 1)).squeeze(-1)
    return (hit_true.double() / tied.sum(-1).double()).sum(1)


def evaluate(model: TactileModel, ds: Any, *, classes: Sequence[str] | None = None,
             timesteps: bool = True, batch_size: int = 32,
             device: str | torch.device = 'cpu', timestep_stride: int = 1
             ) -> dict[str, Any]:
    """Accuracy, confusion matrix and timestep-wise accuracies of ``model`` on ``ds``.

    Args:
        model: a trained :class:`TactileModel`.
        ds: ``(x (L, C, T), y)`` samples (labels in ``classes`` order).
        classes: the model's K class names (default: ``ds.classes``).
        timesteps: also run timestep-wise inference (T forward passes per batch unless
            the model has a faster ``timestep_scores``).
        batch_size: samples per forward pass.
        device: where to run.
        timestep_stride: 1 = every t = 1..T (``model.timestep_scores``); k > 1 = only
            t = k, 2k, ..., T (literal Alg. 1/2 at those times; k× cheaper).

    Returns:
        JSON-able dict: ``accuracy``, ``n_samples``, ``classes``, ``confusion`` (K×K,
        rows = true class, columns = predicted), ``per_class_accuracy``,
        ``branch_accuracy`` (final accuracy of each branch) and, with ``timesteps``,
        ``timestep_accuracy``: ``{name: [acc at t=1..T]}`` for every branch, ``'hybrid'``
        and ``'time_weighted'`` where defined (ties split, :func:`tie_split_hits`), plus
        ``bin_duration_s`` if known.
    """
    data = as_tensor_set(ds)
    classes = list(classes if classes is not None else (data.classes or []))
    K = model.n_classes
    if not classes:
        classes = [str(k) for k in range(K)]
    model = model.to(device).eval()
    conf = np.zeros((K, K), dtype=np.int64)
    T = int(data.x.shape[-1])
    ts_list = list(range(1, T + 1)) if timestep_stride <= 1 else \
        sorted(set(range(timestep_stride, T + 1, timestep_stride)) | {T})
    branch_correct: dict[str, int] = {}
    ts_correct: dict[str, np.ndarray] = {}
    for s in range(0, len(data), batch_size):
        x = data.x[s:s + batch_size].to(device=device, dtype=torch.float32)
        y = data.y[s:s + batch_size].to(device)
        out = model(x)
        pred = out.scores.argmax(-1)
        np.add.at(conf, (y.cpu().numpy(), pred.cpu().numpy()), 1)
        for name, b in out.branches.items():
            branch_correct[name] = branch_correct.get(name, 0) + int(
                (b.argmax(-1) == y).sum())
        if timesteps:
            if timestep_stride > 1:
                sc_all = timestep_scores_at(model, x, ts_list)
            else:
                sc_all = model.timestep_scores(x)
            for name, sc in sc_all.items():  # (T', N, K)
                hit = tie_split_hits(sc, y).cpu().numpy()
                ts_correct[name] = ts_correct.get(name, 0) + hit
    n = len(data)
    res: dict[str, Any] = {
        'accuracy': float(np.trace(conf) / max(n, 1)), 'n_samples': n, 'classes': classes,
        'confusion': conf.tolist(),
        'per_class_accuracy': {c: (float(conf[i, i] / conf[i].sum()) if conf[i].sum()
                                   else None) for i, c in enumerate(classes)},
        'branch_accuracy': {k: v / max(n, 1) for k, v in branch_correct.items()},
    }
    if timesteps:
        res['timestep_accuracy'] = {k: (v / max(n, 1)).tolist() for k, v in
                                    ts_correct.items()}
        res['timesteps'] = ts_list
        binning = data.binning
        bd = getattr(binning, 'bin_duration_s', None)
        if bd is None and isinstance(binning, dict):
            bd = binning.get('bin_duration_s')
        res['bin_duration_s'] = bd
    return res


#: plot style per decision kind (paper Fig. 5/8 naming)
_LABELS = {'hybrid': 'hybrid', 'time_weighted': 'time-weighted hybrid'}


def plot_timesteps(res: dict[str, Any], path: str | os.PathLike, *, title: str = '') -> Path:
    """PNG of timestep-wise accuracy (%), one line per branch/decision."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    ts = res['timestep_accuracy']
    bd = res.get('bin_duration_s')
    fig, ax = plt.subplots(figsize=(6.4, 4.0), dpi=120)
    steps = np.asarray(res.get('timesteps') or range(1, len(next(iter(ts.values()))) + 1))
    for name, acc in ts.items():
        t = steps * (bd if bd else 1)
        style = {'time_weighted': dict(color='tab:red', lw=2),
                 'hybrid': dict(color='black', lw=2)}.get(name, dict(lw=1.2))
        ax.plot(t, 100 * np.asarray(acc), label=_LABELS.get(name, name), **style)
    ax.set_xlabel('time [s]' if bd else 'time bin')
    ax.set_ylabel('accuracy [%] (ties split)')
    ax.set_ylim(0, 100)
    ax.grid(alpha=0.3)
    ax.legend(loc='lower right')
    ax.set_title(title or 'timestep-wise inference (Alg. 1/2)')
    return save_figure(fig, path)


def plot_confusion(res: dict[str, Any], path: str | os.PathLike, *, title: str = '') -> Path:
    """PNG of the confusion matrix (rows true, columns predicted), the sample count
    written in each cell (with more than 20 classes, in the non-zero cells only)."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    conf = np.asarray(res['confusion'])
    K = len(conf)
    fig, ax = plt.subplots(figsize=(max(4, 0.18 * K + 2),) * 2, dpi=120)
    ax.imshow(conf, cmap='Blues')
    top = max(int(conf.max()) if conf.size else 0, 1)
    for (i, j), n in np.ndenumerate(conf):
        if n or K <= 20:
            ax.text(j, i, str(int(n)), ha='center', va='center',
                    fontsize=8 if K <= 12 else 5,
                    color='white' if n > top / 2 else 'black')
    ax.set_xlabel('predicted')
    ax.set_ylabel('true')
    if K <= 40:
        ax.set_xticks(range(K), res['classes'], rotation=90, fontsize=6)
        ax.set_yticks(range(K), res['classes'], fontsize=6)
    ax.set_title(title or f"confusion (accuracy {100 * res['accuracy']:.2f} %)")
    return save_figure(fig, path)


def save_plots(res: dict[str, Any], folder: str | os.PathLike, *, prefix: str = ''
               ) -> list[Path]:
    """``timesteps.png`` (if computed) and ``confusion.png`` in ``folder``."""
    folder = Path(folder)
    out = [plot_confusion(res, folder / f'{prefix}confusion.png')]
    if 'timestep_accuracy' in res:
        out.append(plot_timesteps(res, folder / f'{prefix}timesteps.png'))
    return out


def load_for_bags(ckpt: str | os.PathLike, bags: Sequence[str], *, topic: str | None = None,
                  cache_dir: str | None = None, device: str = 'cpu',
                  layout: SensorLayout | None = None,
                  bag_options: dict[str, Any] | None = None
                  ) -> tuple[Checkpoint, TensorSet]:
    """Load ``ckpt`` and bin ``bags`` with its binning and layout; check layout and classes.

    Args:
        layout: the sensor's ``SensorLayout`` (``--layout``); it must be the checkpoint's
            (taxels, fingers, coordinates; its frame ids may name the bags' fingers
            differently). Default: the checkpoint's layout reads the bags.
        bag_options: more ``open_bags`` keywords (``lsn_ros.datasets.bag_flags``:
            ``label_topic``, ``max_window_s``, ``skip_out_of_range``).

    Returns:
        ``(Checkpoint, TensorSet)`` with labels in the checkpoint's class order.

    Raises:
        lsn_ros.data.layout.LayoutMismatch: ``layout``, or a bag's stored layout, is not
            the checkpoint's.
    """
    from .checkpoint import check_compatible, load_checkpoint, read_raw
    from .data.layout import as_layout, check_same_layout, served_layout
    from .datasets import open_bags
    raw = read_raw(ckpt)
    from .checkpoint import _binning_from_dict
    trained = as_layout(raw['layout'])
    if layout is not None:
        check_same_layout(trained, layout, have_what=f"checkpoint {ckpt}'s layout",
                          want_what='--layout', advice="evaluate with the checkpoint's "
                          'layout (leave out --layout) or train a model for this sensor')
        layout = served_layout(trained, layout)   # its coordinates, --layout's frame ids
    ds = open_bags(bags, binning=_binning_from_dict(raw['binning']), topic=topic,
                   cache_dir=cache_dir, layout=layout if layout is not None else trained,
                   layout_what='--layout' if layout is not None
                   else f"checkpoint {ckpt}'s layout",
                   layout_advice="evaluate on bags of the checkpoint's sensor, or train a "
                   'model for this one (lsn-ros train --bags BAG... --layout ...)',
                   **(bag_options or {}))
    check_compatible(raw, ckpt, layout=getattr(ds, 'layout', None),
                     binning=getattr(ds, 'binning', None))
    ck = load_checkpoint(ckpt, map_location=device)
    data = remap_labels(as_tensor_set(ds), ck.classes, str(ckpt))
    x0 = data.x[:1].float()
    ck.model.check_input(x0)
    return ck, data


def heldout_subset(data: TensorSet, prov: dict[str, Any], path: str = 'checkpoint'
                   ) -> TensorSet:
    """The samples a crossval checkpoint never trained on (its round's test split).

    Raises:
        ValueError: if the checkpoint has no test split or the data set differs in size.
    """
    idx = prov.get('test_indices')
    if not idx:
        raise ValueError(f'{path} records no held-out test split (only checkpoints of '
                         'lsn-ros crossval --checkpoint do)')
    if prov.get('n_samples') not in (None, len(data)):
        raise ValueError(f"{path} was cross-validated on {prov['n_samples']} samples, these "
                         f'bags hold {len(data)}: pass the same bags in the same order')
    return data.subset(idx)


# --------------------------------------------------------------------------- slip stream
@torch.no_grad()
def replay_slip_stream(engine: Any, bag: str | os.PathLike, *,
                       layout: SensorLayout | None = None,
                       topic: str | None = None) -> tuple[list[int], list[int], int]:
    """Feed a bag's packets, in bag order, to a :class:`lsn_ros.engine.SlipEngine` (as
    the slip_detector node does: ``push(events, stamp)`` per packet).

    Returns:
        ``(rises_ns, ready_ns, n_decisions)``: the sensor time of each alarm turn-on, the
        last event time of the packet that produced it, and the decision count.
    """
    from .data import bags as bagmod
    engine.reset()
    rises: list[int] = []
    ready: list[int] = []
    n = 0
    kw = {'topic': topic} if topic else {}
    for pk in bagmod.iter_event_packets(bag, layout=layout, **kw):
        ev = pk.events
        decs = engine.push(ev, pk.stamp_ns)
        n += len(decs)
        t_last = int(ev['t'][-1]) if len(ev) else int(pk.stamp_ns)
        for d in decs:
            if d.changed and d.alarm:
                rises.append(int(d.t_ns))
                ready.append(max(t_last, int(d.t_ns)))
    return rises, ready, n


def evaluate_slip_stream(ck: Checkpoint, bag_paths: Sequence[str | os.PathLike], *,
                         stride: int = 10, on_threshold: float = 0.6,
                         off_threshold: float = 0.4, debounce: int = 2,
                         decision: str = 'stream', lag_s: float = -1.0,
                         gap_reset_s: float = 0.2, slip_class: str = '',
                         topic: str | None = None,
                         label_topic: str | None = None,
                         global_frames: Sequence[str] | None = None,
                         policy: Any = None) -> dict[str, Any]:
    """Replay each slip bag (its episodes: :func:`lsn_ros.data.bags.read_episodes`)
    through the streaming :class:`~lsn_ros.engine.SlipEngine` the slip_detector node
    uses (defaults = the node's parameters) and judge the alarms from the true onsets
    (:func:`slip_stream_metrics`, over all bags together, plus ``per_bag``).
    ``global_frames`` (``--global-frames``) replace the checkpoint layout's; ``policy``
    (a :class:`~lsn_ros.engine.CusumPolicy`, say) replaces the debounce policy of
    ``on_threshold`` / ``off_threshold`` / ``debounce``."""
    from . import engine as eng
    from . import serving
    from .data.bags import find_bags
    from .data.layout import with_global_frames
    paths = find_bags([str(b) for b in bag_paths])
    if policy is None:
        policy = eng.SlipPolicy(on_threshold, off_threshold, debounce)
    e = eng.SlipEngine(ck.model, list(ck.classes), ck.binning, stride=stride,
                       policy=policy, slip_class=slip_class, decision=decision,
                       gap_reset_s=gap_reset_s,
                       lag_ns=serving.default_lag_ns(ck.layout, lag_s, ck.binning))
    all_eps: list[Any] = []
    all_rises: list[int] = []
    all_ready: list[int] = []
    per_bag = {}
    n_dec = 0
    for p, eps, shift in bag_episodes(paths, label_topic=label_topic):  # one stream
        if not eps:
            continue
        rises, ready, n = replay_slip_stream(e, p, topic=topic, layout=with_global_frames(
            ck.layout, global_frames))
        n_dec += n
        per_bag[str(p)] = slip_stream_metrics(eps, rises, ready_ns=ready)
        all_eps += [_shifted_episode(x, shift) for x in eps]
        all_rises += [r + shift for r in rises]
        all_ready += [r + shift for r in ready]
    if not all_eps:
        raise ValueError('no labelled episodes in ' + ', '.join(map(str, paths)) +
                         ' (README "Bags": stable / slip labels and end markers)')
    res = slip_stream_metrics(all_eps, all_rises, ready_ns=all_ready)
    res['per_bag'] = per_bag
    res['n_decisions'] = n_dec
    res['engine'] = {'decision': decision, 'stride': stride, 'on_threshold': on_threshold,
                     'off_threshold': off_threshold, 'debounce': debounce,
                     'gap_reset_s': gap_reset_s,
                     'lag_ns': serving.default_lag_ns(ck.layout, lag_s, ck.binning),
                     'slip_class': e.classes[e.slip_index], 'policy': repr(policy)}
    return res


def format_slip_stream(res: dict[str, Any]) -> list[str]:
    """Printable lines of :func:`evaluate_slip_stream`'s result."""
    def line(name: str, r: dict[str, Any]) -> str:
        lat = r['latency_ms']
        rec = '-' if r['recall'] is None else f"{100 * r['recall']:.1f} %"
        fa = r['false_alarms_per_stable_window']
        fpm = r['false_alarms_per_minute']
        txt = (f"{name:>14}: recall {rec} ({r['detected']}/{r['n_slip']}), false alarms "
               f"{r['false_alarms']} in {r['stable_windows']} stable windows"
               + ('' if fa is None else f' ({fa:.3f}/window, {fpm:.2f}/min)'))
        if lat['p50'] is not None:
            txt += f", onset->alarm p50 {lat['p50']:.0f} ms p99 {lat['p99']:.0f} ms"
        return txt
    out = [line('slip (all)', res)]
    for k, r in res.get('per_kind', {}).items():
        out.append(line(k or '?', r))
    return out


def add_source_arguments(p: argparse.ArgumentParser) -> None:
    """What a command that reads a checkpoint and bags takes (eval, energy): ``--checkpoint``
    (alias ``--ckpt``),
    ``--bags`` | ``--tactilesgnet``, ``--topic``, the bag flags, ``--layout``,
    ``--heldout``, ``--no-verify-bags``; :func:`open_for_cli` reads them."""
    p.add_argument('--checkpoint', '--ckpt', dest='checkpoint', required=True, metavar='CKPT',
                   help='checkpoint (lsn-ros train --checkpoint; --ckpt: the same)')
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument('--bags', nargs='+', metavar='BAG',
                     help='rosbag2 bags (folders or .mcap/.db3 files) with labelled grasps')
    src.add_argument('--tactilesgnet', metavar='DIR', help='a TactileSGNet release folder')
    p.add_argument('--topic', default=None,
                   help="event topic in the bags (default: the bags' event topic)")
    from .datasets import add_bag_flags
    add_bag_flags(p)
    from .data.layout import LAYOUT_HELP
    p.add_argument('--layout', default=None, metavar='NAME|YAML',
                   help=LAYOUT_HELP + "; must be the checkpoint's (default: the "
                   "checkpoint's layout reads the bags)")
    p.add_argument('--heldout', action='store_true',
                   help="use only the crossval round's test split stored in the "
                        'checkpoint (lsn-ros crossval --checkpoint; same bags, same order)')
    p.add_argument('--no-verify-bags', action='store_true',
                   help='do not compare the bags with the sha256 the checkpoint recorded for '
                        'bags of the same path/name at training (another bag of that name)')


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_source_arguments(p)
    p.add_argument('--json', default=None, metavar='OUT', help='write the results here')
    p.add_argument('--plots', '--log-dir', dest='plots', default=None, metavar='DIR',
                   help='write timesteps.png and confusion.png here (--log-dir: the same)')
    p.add_argument('--no-timesteps', action='store_true',
                   help='skip timestep-wise inference (T forward passes)')
    p.add_argument('--timestep-stride', type=int, default=1, metavar='K',
                   help='timestep-wise accuracy only at t = K, 2K, ..., T (K× cheaper)')
    p.add_argument('--batch-size', type=int, default=32, help='samples per forward pass')
    p.add_argument('--device', default='auto',
                   help='auto (CUDA when available, else CPU), cpu, cuda, cuda:N')
    p.add_argument('--cache-dir', default=None, help='binning cache folder (default: none)')
    s = p.add_argument_group('slip stream (checkpoints with a slip class, bags of '
                             'episodes; defaults = the slip_detector node\'s parameters)')
    s.add_argument('--no-stream', action='store_true',
                   help='skip replaying the episodes through the streaming SlipEngine')
    s.add_argument('--decision', default='stream', choices=('stream', 'window'),
                   help='stream: the model runs on, its state carried over; window: the '
                        'model re-runs on the last window of bins at every decision')
    s.add_argument('--stride', type=int, default=10, help='one decision every N bins')
    s.add_argument('--on-threshold', type=float, default=0.6,
                   help='slip probability that raises the alarm')
    s.add_argument('--off-threshold', type=float, default=0.4,
                   help='slip probability below which the alarm clears')
    s.add_argument('--debounce', type=int, default=2,
                   help='consecutive decisions above on-threshold before the alarm')
    s.add_argument('--lag-s', type=float, default=-1.0,
                   help='binner lag (negative: automatic, 10 ms for two fingers)')
    s.add_argument('--quiet-reset-s', type=float, default=0.2,
                   help='a gap this long restarts the stream and clears the alarm')
    s.add_argument('--policy', default='debounce', choices=('debounce', 'cusum'),
                   help='alarm policy: debounce votes, or evidence accumulation (CUSUM '
                        'of the decisions\' log-odds)')
    s.add_argument('--cusum-drift', type=float, default=0.0,
                   help='CUSUM: log-odds a decision must exceed to add evidence')
    s.add_argument('--cusum-threshold', type=float, default=4.0,
                   help='CUSUM: evidence (nats) that raises the alarm')
    s.add_argument('--operating-point', default='checkpoint',
                   choices=('checkpoint', 'parameters'),
                   help='checkpoint: the decision policy the checkpoint records, when it '
                        'records one (as the slip_detector node); parameters: always '
                        '--decision, --stride, --policy and the thresholds')
    s.add_argument('--curve', action='store_true',
                   help='also sweep the operating points (strides, policies, thresholds): '
                        'print the latency <-> false-alarm front and the pick within '
                        '--fa-budget, write slip_curve.png to --plots')
    s.add_argument('--fa-budget', type=float, default=1.0,
                   help='--curve: false alarms per 100 stable windows the pick may cost')
    s.add_argument('--robustness', action='store_true',
                   help='also judge the operating point on synthetic held-out streams at '
                        'the corners of the randomised sensor ranges and beyond')
    s.add_argument('--robustness-per-class', type=int, default=20,
                   help='--robustness: slip and stable episodes per sensor corner')
    from .cliconfig import add_config_flags
    add_config_flags(p, 'eval')


#: ``lsn-ros`` reads ``--config`` before parsing (:func:`lsn_ros.cliconfig.parse_with_config`)
CONFIG_FILE = True


def open_for_cli(args: argparse.Namespace, prog: str, *, device: str = 'cpu',
                 remap: bool = True) -> tuple[Any, TensorSet] | int:
    """The checkpoint and data an ``eval``/``energy`` command line names (``--checkpoint`` with
    ``--bags`` or ``--tactilesgnet``, optionally ``--heldout``); on failure prints one line
    and returns the exit code (3 refused mismatch, 2 other errors).

    ``remap`` re-indexes a TactileSGNet folder's labels to the checkpoint's classes
    (bags are always matched by class name in :func:`load_for_bags`)."""
    from .checkpoint import CheckpointError, CheckpointMismatch, load_checkpoint, read_raw
    from .data.layout import check_same_layout, LayoutMismatch, resolve_layout, served_layout
    try:
        layout = resolve_layout(getattr(args, 'layout', None))
        if args.tactilesgnet:
            from .datasets import load_tactilesgnet, merge_to_binning
            if layout is not None:
                trained = read_raw(args.checkpoint)['layout']
                check_same_layout(trained, layout,
                                  have_what=f"checkpoint {args.checkpoint}'s layout",
                                  want_what='--layout', advice="leave out --layout")
                layout = served_layout(trained, layout)
            data = load_tactilesgnet(args.tactilesgnet, layout=layout)
            # trained with --merge-bins K: the release's bins merged as in training
            data = merge_to_binning(data, read_raw(args.checkpoint).get('binning'))
            ck = load_checkpoint(args.checkpoint, layout=data.layout, binning=data.binning,
                                 map_location=device)
            if remap:
                data = remap_labels(data, ck.classes, str(args.checkpoint))
        else:
            ck, data = load_for_bags(args.checkpoint, args.bags, topic=args.topic,
                                     cache_dir=args.cache_dir, device=device, layout=layout,
                                     bag_options=bag_flags(args))
        if not getattr(args, 'no_verify_bags', False):  # bags changed since training?
            from .checkpoint import verify_sources
            verify_sources(ck.provenance, getattr(data, 'sources', None), args.checkpoint,
                           same_set=bool(args.heldout),
                           escape='--no-verify-bags skips this check')
        if args.heldout:
            data = heldout_subset(data, ck.provenance, str(args.checkpoint))
    except (CheckpointMismatch, LayoutMismatch) as exc:
        print(f'{prog}: refused: {exc}', file=sys.stderr)
        return 3
    except (CheckpointError, ValueError, FileNotFoundError) as exc:
        print(f'{prog}: error: {exc}', file=sys.stderr)
        return 2
    return ck, data


def _cli_point(args: argparse.Namespace) -> Any:
    from .slip_curve import OperatingPoint
    return OperatingPoint.of(args)


def _use_recorded_point(args: argparse.Namespace, ck: Checkpoint) -> None:
    """``--operating-point checkpoint``: the checkpoint's recorded decision policy (if
    any) replaces the slip stream options, as in the slip_detector node."""
    from .slip_curve import checkpoint_point
    rec = checkpoint_point(ck.provenance) if args.operating_point == 'checkpoint' else None
    if rec is None:
        return
    args.decision, pt = rec
    vars(args).update(pt.as_dict())
    print(f'  operating point recorded in the checkpoint: {args.decision} decisions, '
          f'{pt.label()} (--operating-point parameters uses the options)')


def _slip_reports(args: argparse.Namespace, ck: Checkpoint, res: dict[str, Any]) -> None:
    """``--curve`` and ``--robustness``: printed, and kept in ``res``."""
    from . import slip_curve as sc
    from .data.layout import with_global_frames
    if args.curve:
        rows = sc.operating_curve(ck, args.bags, decision=args.decision, lag_s=args.lag_s,
                                  gap_reset_s=args.quiet_reset_s, topic=args.topic,
                                  label_topic=getattr(args, 'label_topic', None),
                                  layout=with_global_frames(
                                      ck.layout, getattr(args, 'global_frames', None)))
        pick = sc.pick_operating_point(rows, budget=args.fa_budget / 100)
        res['slip_curve'] = {'points': rows, 'picked': pick,
                             'fa_budget_per_100_windows': args.fa_budget}
        for line in sc.format_curve(rows, pick):
            print('  ' + line)
        if pick is None:
            print(f'  no operating point reaches {100 * sc.MIN_RECALL:g} % recall within '
                  f'{args.fa_budget:g} false alarms per 100 stable windows')
        if args.plots:
            print(f"wrote {sc.plot_curve(rows, Path(args.plots) / 'slip_curve.png', picked=pick)}")
    if args.robustness:
        rows = sc.robustness_table(ck, _cli_point(args), decision=args.decision,
                                   per_class=args.robustness_per_class)
        res['slip_robustness'] = rows
        print('  robustness (synthetic held-out streams, seed 2, this operating point):')
        for line in sc.format_robustness(rows):
            print('  ' + line)


def run(args: argparse.Namespace) -> int:
    if getattr(args, 'print_config', False):
        from .cliconfig import config_dict, dump_config
        p = argparse.ArgumentParser()
        add_arguments(p)
        print(dump_config(config_dict(p, args), header=[
            'lsn-ros eval options: lsn-ros eval --config FILE; options on the command line '
            'override the file']), end='')
        return 0
    from .distributed import resolve_device
    args.device = resolve_device(args.device)
    opened = open_for_cli(args, 'lsn-ros eval', device=args.device)
    if isinstance(opened, int):
        return opened
    ck, data = opened
    res = evaluate(ck.model, data, classes=ck.classes, timesteps=not args.no_timesteps,
                   batch_size=args.batch_size, device=args.device,
                   timestep_stride=args.timestep_stride)
    res['checkpoint'] = str(args.checkpoint)
    res['model'] = ck.meta['model_config']['name']
    res['bags'] = [str(b) for b in args.bags] if args.bags else [args.tactilesgnet]
    print(f"{res['model']}: accuracy {100 * res['accuracy']:.2f} % on {res['n_samples']} "
          f"samples" + ''.join(f"; {k} {100 * v:.2f} %"
                               for k, v in res['branch_accuracy'].items()))
    if 'timestep_accuracy' in res:
        for k, v in res['timestep_accuracy'].items():
            q = [v[max(0, int(np.ceil(len(v) * f)) - 1)] for f in (0.25, 0.5, 0.75, 1.0)]
            print(f'  timestep-wise {k:>14}: ' + ' '.join(
                f'{int(f * 100)}% of T: {100 * a:5.1f}' for f, a in
                zip((0.25, 0.5, 0.75, 1.0), q)))
    from .engine import SLIP_CLASS_NAMES
    if args.bags and not args.no_stream and any(c in SLIP_CLASS_NAMES for c in ck.classes):
        try:
            _use_recorded_point(args, ck)
            res['slip_stream'] = evaluate_slip_stream(
                ck, args.bags, stride=args.stride, on_threshold=args.on_threshold,
                off_threshold=args.off_threshold, debounce=args.debounce,
                decision=args.decision, lag_s=args.lag_s, gap_reset_s=args.quiet_reset_s,
                topic=args.topic, label_topic=getattr(args, 'label_topic', None),
                global_frames=getattr(args, 'global_frames', None),
                policy=_cli_point(args).make_policy())
            for line in format_slip_stream(res['slip_stream']):
                print('  ' + line)
            _slip_reports(args, ck, res)
        except ValueError as exc:
            print(f'lsn-ros eval: slip stream: {exc}', file=sys.stderr)
            return 2
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(res, indent=1))
    if args.plots:
        for p in save_plots(res, args.plots):
            print(f'wrote {p}')
    return 0
