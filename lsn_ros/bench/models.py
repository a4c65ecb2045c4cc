"""``lsn-ros bench models``: training samples/s and single-sample inference ms per model,
against a naive per-step implementation of the same model (same weights, same outputs).

The naive reference is written the way the published code runs (TactileSGNet /
TactileLSN ``tactileSGNet*.py``): a Python loop over the T time steps (spatial branch) and
over the L locations (temporal branch), calling torch_geometric's ``TAGConv`` (when
installed; else our TAGConv) and the FC layers once per step, with the membrane update
``mem = mem * decay * (1 - spike) + op(x)`` per layer. The fast models apply each linear
map to all steps at once and run only the element-wise recurrence sequentially.

Before timing, every model is run in float64 next to its naive twin on the same input and
the outputs (scores, branch vectors) are asserted equal. SRM models use
``lsn_ros.bench.naive_srm`` when it is there; models without a naive twin are timed alone.

Timings are medians of ``--reps`` repetitions (naive: ``--naive-reps``), on one intra-op
thread by default (``--threads``); ``--clock cpu`` measures process CPU time instead of
wall time, which stays meaningful on a machine shared with other jobs. Say which machine
it ran on.
"""
from __future__ import annotations

import argparse
import copy
import importlib
import platform
import statistics
import time
from typing import Any, Callable

import torch
from torch import Tensor

DEFAULT_MODELS = ('hybrid_lif_gnn', 'tactile_sgnet', 'tactile_sgnet_mlp', 'temporal_sgnn',
                  'recurrent_gnn')
#: the slip streaming table: the hybrids next to Tactile-SNN (the former default)
SLIP_MODELS = ('hybrid_srm_fc', 'hybrid_lif_gnn', 'tactile_snn')
#: the slip configuration: 2 NeuTouch fingers, 2 polarities, T = 150 bins of 1 ms
SLIP_CONFIG = {'n_locations': 78, 'n_channels': 2, 'n_steps': 150, 'n_classes': 2}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of ``lsn-ros bench models``, in four groups (the order of the
    options, and so of the parsed namespace, is the order they are added in)."""
    _add_model_arguments(parser.add_argument_group('models and input'))
    _add_timing_arguments(parser.add_argument_group('timing'))
    _add_slip_arguments(parser.add_argument_group('slip streaming table'))
    _add_pyg_arguments(parser.add_argument_group('PyTorch Geometric table and output'))


def _add_model_arguments(g: Any) -> None:
    """Which models, and the input they are timed on (N, T, L, K, spike rate)."""
    g.add_argument('--models', nargs='*', default=None,
                   help='registry names (default: the LIF-GNN family and, when '
                        'registered, the SRM and baseline models)')
    g.add_argument('--batch', type=int, default=8, help='training batch N')
    g.add_argument('--steps', type=int, default=250, help='time bins T')
    g.add_argument('--locations', type=int, default=39, choices=(39, 78),
                   help='L (NeuTouch, 1 or 2 fingers)')
    g.add_argument('--classes', type=int, default=36, help='K')
    g.add_argument('--rate', type=float, default=0.05, help='input spike probability')


def _add_timing_arguments(g: Any) -> None:
    """Repetitions, the naive reference and its check, threads, clock, precision and
    the neuron loops the fast models use."""
    g.add_argument('--reps', type=int, default=3, help='timed reps (fast models)')
    g.add_argument('--naive-reps', type=int, default=1, help='timed reps (naive)')
    g.add_argument('--no-naive', action='store_true', help='time the fast models only')
    g.add_argument('--no-check', action='store_true',
                   help='skip the float64 naive == fast output check')
    g.add_argument('--threads', type=int, default=1,
                   help='torch intra-op threads (default 1: on a shared 2-core machine '
                        'two threads make every small per-step op wait for a '
                        'descheduled worker, which slows the naive loops ~10x and '
                        'the measurement becomes noise; 0 = torch default)')
    g.add_argument('--rebuild-graphs', action='store_true',
                   help='naive LIF-GNN twins also rebuild the graph object from edge '
                        'lists at every step, as the reference code does')
    g.add_argument('--clock', choices=('wall', 'cpu'), default='wall',
                   help="'cpu': process CPU time (with --threads 1, robust to other "
                        'jobs on a shared machine)')
    g.add_argument('--no-stream', action='store_true',
                   help='skip the per-bin streamer timing')
    g.add_argument('--precision', choices=('fp32', 'bf16', 'auto'), default='auto',
                   help="fast models' training step in fp32 or bf16 mixed precision "
                        '(torch.autocast; the naive twin stays fp32); auto: bf16 where '
                        'the CPU computes it natively, as training picks it')
    g.add_argument('--no-native', action='store_true',
                   help='fast models use their Python neuron loops instead of the '
                        'native C kernels (as LSN_ROS_NATIVE=0)')


def _add_slip_arguments(g: Any) -> None:
    """Whether and how the slip streaming table runs."""
    g.add_argument('--no-slip', action='store_true',
                   help='skip the slip streaming table (78 taxels x 2 polarities, '
                        'T = 150 bins of 1 ms, 2 classes)')
    g.add_argument('--slip-only', action='store_true',
                   help='only the slip streaming table')
    g.add_argument('--slip-models', nargs='*', default=list(SLIP_MODELS),
                   help='models of the slip streaming table')
    g.add_argument('--slip-windows', type=int, default=4,
                   help='windows of T bins streamed per model (per-bin samples: '
                        '2 x windows x T)')
    g.add_argument('--stride', type=int, default=10,
                   help='slip decision every STRIDE bins (SlipEngine default 10)')


def _add_pyg_arguments(g: Any) -> None:
    """The PyTorch Geometric side-by-side table, the quick mode, hyper-parameters, the
    JSON output, the op breakdown and the seed."""
    g.add_argument('--no-pyg', action='store_true',
                   help='skip the side-by-side training step against PyTorch Geometric')
    g.add_argument('--pyg-only', action='store_true',
                   help='only the PyTorch Geometric side-by-side table')
    g.add_argument('--pyg-reps', type=int, default=20,
                   help='timed training steps per variant of the PyG table (p50 / p99 '
                        'over these; the literal per-step reference: --naive-reps)')
    g.add_argument('--short', action='store_true',
                   help='quick mode (tests): only the PyG table, T=12, 3 reps, no '
                        'literal per-step reference, no slip table')
    g.add_argument('--model-arg', action='append', default=[], metavar='KEY=VALUE',
                   help='hyper-parameter of the LIF-GNN models, as for lsn-ros train '
                        '(e.g. finger_layout=stacked with --locations 78)')
    g.add_argument('--json', default=None, metavar='OUT',
                   help='also write the PyG table (rows, settings, load average) here')
    g.add_argument('--breakdown', type=int, default=0, metavar='N',
                   help='with the PyG table: where our training step goes, the N '
                        'costliest torch ops (by input shapes) over --pyg-reps '
                        'profiled steps (torch.profiler, self CPU time)')
    g.add_argument('--seed', type=int, default=0)


# --------------------------------------------------------------------------- naive LIF-GNN
def _pyg_tagconv(dense: Any) -> Callable[[Tensor, Tensor], Tensor] | None:
    """A torch_geometric TAGConv with the weights of our DenseTAGConv, or None."""
    try:
        from torch_geometric.nn import TAGConv
    except ImportError:
        return None
    conv = TAGConv(dense.in_channels, dense.out_channels, K=dense.k)
    w = dense.lin.weight
    with torch.no_grad():
        for k, lin in enumerate(conv.lins):
            lin.weight = torch.nn.Parameter(w[:, k * dense.in_channels:
                                              (k + 1) * dense.in_channels].clone())
        conv.bias = torch.nn.Parameter(dense.lin.bias.clone())
    conv = conv.to(w.dtype)
    # share the trained parameters: gradients of the naive step reach the same tensors
    # in spirit; timings only need the same sizes and graph
    return conv


class NaiveLIFGNN:
    """Per-step reference of a :class:`~lsn_ros.snn.lif_gnn.LIFGNN` (same weights)."""

    def __init__(self, model: Any, rebuild_graphs: bool = False):
        from lsn_ros.snn.graphs import spatial_graph, temporal_graph
        self.m = model
        self.rebuild = rebuild_graphs
        hp = model.hp
        self.graph_lib = 'torch_geometric'
        self.s_conv = self.t_conv = None
        # the stacked finger layout: F fingers' taxel p = one node, one MST over a pad
        self.fingers = getattr(model, 'n_fingers', 1)
        if 'spatial' in model.BRANCHES and model.SPATIAL_INPUT == 'tagconv':
            if self.fingers > 1:
                per = model.n_locations // self.fingers
                self.s_ei = spatial_graph(hp['coords'][:per])
            else:
                self.s_ei = spatial_graph(hp['coords'], hp['taxels_per_finger'])
            self.s_conv = _pyg_tagconv(model.s_conv)
        if 'temporal' in model.BRANCHES:
            self.t_ei = temporal_graph(model.n_steps, hp['temporal_graph'])
            self.t_conv = _pyg_tagconv(model.t_conv)
        if rebuild_graphs:
            self.graph_lib += ' (graph objects rebuilt per step, as the reference code)'
        if (self.s_conv is None and hasattr(model, 's_conv')) or (
                self.t_conv is None and hasattr(model, 't_conv')):
            self.graph_lib = 'lsn_ros DenseTAGConv (torch_geometric not installed)'

    def _graph(self, x: Tensor, ei: Tensor) -> tuple[Tensor, Tensor]:
        """The reference code builds a ``Data`` graph from Python edge lists at every step
        (``TactileSpatialGraph.__call__`` / ``TactileTemporalGraph.__call__``)."""
        if not self.rebuild:
            return x, ei
        from torch_geometric.data import Data
        lists = getattr(self, '_lists', {})
        key = id(ei)
        if key not in lists:
            lists[key] = (ei[0].tolist(), ei[1].tolist())
            self._lists = lists
        o, e = lists[key]
        d = Data(x=x, edge_index=torch.tensor([o, e], dtype=torch.long))
        return d.x, d.edge_index

    def parameters(self):
        ps = list(self.m.parameters())
        for c in (self.s_conv, self.t_conv):
            if c is not None:
                ps += list(c.parameters())
        return ps

    def _upd(self, op: Tensor, mem: Tensor, spike: Tensor) -> tuple[Tensor, Tensor]:
        m = self.m
        if m.spiking:
            from lsn_ros.snn.neurons import spike_fn
            mem = mem * m.lif.decay * (1.0 - spike) + op
            return mem, spike_fn(mem, m.lif)
        from lsn_ros.snn.neurons import ACTIVATIONS
        mem = mem * m.rec.decay + op
        return mem, ACTIVATIONS[m.rec.activation](mem)

    def __call__(self, x: Tensor) -> dict[str, Tensor]:
        m = self.m
        if self.fingers > 1:  # the reference: torch.cat((x[:, :39], x[:, 39:]), dim=-2)
            per = x.shape[1] // self.fingers
            x = torch.cat([x[:, f * per:(f + 1) * per] for f in range(self.fingers)], dim=2)
        n, L, C, T = x.shape
        z = lambda *s: torch.zeros(n, *s, dtype=x.dtype)  # noqa: E731
        br: dict[str, Tensor] = {}
        Fc, (H1, H2), K = int(m.hp['conv_channels']), m.hp['hidden'], m.n_classes
        if 'spatial' in m.BRANCHES:
            c_mem = c_spk = z(L * Fc)
            h = [[z(H1), z(H1)], [z(H2), z(H2)], [z(K), z(K)]]
            acc = z(K)
            for t in range(T):  # simulation time steps
                xt = x[..., t]  # (N, L, C)
                if m.SPATIAL_INPUT == 'tagconv':
                    op = (self.s_conv(*self._graph(xt, self.s_ei)) if self.s_conv is not None
                          else m.s_conv(xt)).reshape(n, -1)
                else:
                    op = m.s_fc0(xt.reshape(n, -1))
                c_mem, c_spk = self._upd(op, c_mem, c_spk)
                h[0] = list(self._upd(m.s_fc1(c_spk), *h[0]))
                h[1] = list(self._upd(m.s_fc2(h[0][1]), *h[1]))
                h[2] = list(self._upd(m.s_fc3(h[1][1]), *h[2]))
                acc = acc + h[2][1]
            br['spatial'] = acc / T
        if 'temporal' in m.BRANCHES:
            t_mem = t_spk = z(T, Fc)
            h = [[z(H1), z(H1)], [z(H2), z(H2)], [z(K), z(K)]]
            acc = z(K)
            for loc in m.order.tolist():  # locations in the location order
                xl = x[:, loc].transpose(1, 2)  # (N, T, C): the temporal graph's nodes
                op = (self.t_conv(*self._graph(xl, self.t_ei)) if self.t_conv is not None
                      else m.t_conv(xl))
                t_mem, t_spk = self._upd(op, t_mem, t_spk)
                h[0] = list(self._upd(m.t_fc1(t_spk.reshape(n, -1)), *h[0]))
                h[1] = list(self._upd(m.t_fc2(h[0][1]), *h[1]))
                h[2] = list(self._upd(m.t_fc3(h[1][1]), *h[2]))
                acc = acc + h[2][1]
            br['temporal'] = acc / L
        br['scores'] = m.fuse(br)
        return br


def naive_for(model: Any, rebuild_graphs: bool = False
              ) -> tuple[Callable[[Tensor], dict[str, Tensor]], Any, str] | None:
    """``(forward, params_owner, note)`` of the naive twin of ``model``, or None."""
    from lsn_ros.snn.lif_gnn import LIFGNN
    if isinstance(model, LIFGNN):
        nv = NaiveLIFGNN(model, rebuild_graphs)
        return nv, nv, nv.graph_lib
    try:
        mod = importlib.import_module('lsn_ros.bench.naive_srm')
    except ModuleNotFoundError:
        return None
    make = getattr(mod, 'naive_for', None)
    if make is None:
        return None
    res = make(model)
    if res is None:
        return None
    fwd = res if callable(res) else res[0]
    return fwd, model, getattr(mod, 'NOTE', 'naive_srm')


# --------------------------------------------------------------------------- PyG side by side
class PygTAGConv(torch.nn.Module):
    """Drop-in for a :class:`~lsn_ros.snn.tagconv.DenseTAGConv`: torch_geometric's
    ``TAGConv`` (the reference code's layer, same weights) on the disjoint union of the
    graphs of every leading index, as a PyG ``Batch`` would hand it: ``x (..., V, F_in)``
    -> ``(..., V, F_out)``. ``gcn_norm`` runs on every call (PyG's default
    ``cached=False``, as in the reference)."""

    def __init__(self, dense: Any):
        super().__init__()
        conv = _pyg_tagconv(dense)
        if conv is None:
            raise ModuleNotFoundError('torch_geometric is not installed')
        self.conv = conv
        self.n_nodes, self.in_channels = dense.n_nodes, dense.in_channels
        self.register_buffer('edge_index', dense.edge_index.clone(), persistent=False)
        self._batched: dict[int, Tensor] = {}

    def forward(self, x: Tensor) -> Tensor:
        lead, v = x.shape[:-2], self.n_nodes
        b = x[..., 0, 0].numel()
        ei = self._batched.get(b)
        if ei is None:  # the Batch's edge index: graph g's nodes at g·V .. g·V + V - 1
            off = torch.arange(b, device=x.device)[None, :, None] * v
            ei = (self.edge_index[:, None, :] + off).reshape(2, -1)
            self._batched[b] = ei
        out = self.conv(x.reshape(b * v, self.in_channels), ei)
        return out.reshape(*lead, v, -1)


def pyg_variant(model: Any) -> Any:
    """A copy of LIF-GNN ``model`` whose TAGConv layers are torch_geometric's
    (:class:`PygTAGConv`, same weights); everything else (FC layers, neurons, loss) is the
    same code. Raises ModuleNotFoundError without torch_geometric."""
    twin = copy.deepcopy(model)
    for name in ('s_conv', 't_conv'):
        if hasattr(twin, name):
            setattr(twin, name, PygTAGConv(getattr(model, name)))
    return twin


def _step_times(step: Callable[[], None], reps: int, warmup: int = 1) -> list[float]:
    for _ in range(warmup):
        step()
    ts = []
    for _ in range(max(1, reps)):
        t0 = CLOCK()
        step()
        ts.append(CLOCK() - t0)
    return ts


def pyg_side_by_side(args: argparse.Namespace, name: str = 'hybrid_lif_gnn',
                     literal: bool = True) -> list[dict[str, Any]]:
    """One training step (Adam, forward + MSE loss + backward, batch ``args.batch``) of
    ``name`` three ways on the same input: lsn_ros (DenseTAGConv), the same model with
    torch_geometric's TAGConv, and (``literal``) the reference code's per-step loop with
    PyG's TAGConv (:class:`NaiveLIFGNN`). Before timing, each variant's float64 output
    is asserted equal to ours.

    Returns:
        rows ``{'variant', 'n', 'p50_s', 'p99_s', 'ratio'}`` (ratio = p50 / p50 of ours).
    """
    import numpy as np
    from lsn_ros.train import keep_freed_memory
    keep_freed_memory()   # as lsn-ros train does (every variant runs under it)
    model = _build(name, args)
    g = torch.Generator().manual_seed(args.seed)
    n, L, T = args.batch, args.locations, args.steps
    x = (torch.rand(n, L, 2, T, generator=g) < args.rate).float()
    y = torch.randint(0, args.classes, (n,), generator=g)
    pyg = pyg_variant(model)
    with torch.no_grad():  # equal outputs before any timing
        a, b = copy.deepcopy(model).double(), pyg_variant(model).double()
        oa, ob = a(x[:2].double()), b(x[:2].double())
        if not (torch.allclose(oa.scores, ob.scores, atol=1e-9, rtol=1e-9) and all(
                torch.equal(oa.spikes[k], ob.spikes[k]) for k in oa.spikes)):
            raise AssertionError(f'{name}: the PyG-TAGConv variant differs from lsn_ros')
    if literal:
        _check_equal(model, x[:2])
    bf16 = args.precision == 'bf16'
    variants: list[tuple[str, Callable[[], None], int]] = []
    for label, m in ((f'lsn_ros {name} (DenseTAGConv)', model),
                     ('same model, torch_geometric TAGConv', pyg)):
        m.train()
        variants.append((label, _train_step(m, m, lambda o, m=m: m.loss(o, y),
                                            list(m.parameters()), x, bf16=bf16), args.pyg_reps))
    if literal:
        nv = NaiveLIFGNN(model)
        target = torch.nn.functional.one_hot(y, args.classes).float()
        variants.append(('reference per-step loop, torch_geometric TAGConv',
                         _train_step(model, nv, lambda o: torch.nn.functional.mse_loss(
                             o['scores'], target), nv.parameters(), x, ours=False),
                         args.naive_reps))
    rows = []
    for label, step, reps in variants:
        ts = np.asarray(_step_times(step, reps))
        rows.append({'variant': label, 'n': len(ts), 'p50_s': float(np.percentile(ts, 50)),
                     'p99_s': float(np.percentile(ts, 99))})
    for r in rows:
        r['ratio'] = r['p50_s'] / rows[0]['p50_s']
    if getattr(args, 'breakdown', 0):
        rows[0]['breakdown'] = step_breakdown(variants[0][1], args.pyg_reps, args.breakdown)
    return rows


def step_breakdown(step: Callable[[], None], reps: int, top: int) -> list[dict[str, Any]]:
    """Where a training step goes: the ``top`` costliest torch ops of ``reps`` profiled
    steps (torch.profiler, grouped by op and input shapes, self CPU time), each
    ``{'op', 'shapes', 'calls_per_step', 'ms_per_step', 'share'}`` (share of the profiled
    self CPU time); a last row ``'(all other ops)'``."""
    from torch.profiler import ProfilerActivity, profile
    step()
    with profile(activities=[ProfilerActivity.CPU], record_shapes=True) as prof:
        for _ in range(max(1, reps)):
            step()
    evs = [e for e in prof.key_averages(group_by_input_shape=True)
           if e.self_cpu_time_total > 0]
    total = sum(e.self_cpu_time_total for e in evs) or 1.0
    evs.sort(key=lambda e: -e.self_cpu_time_total)
    n = max(1, reps)
    out = [{'op': e.key, 'shapes': [list(s) for s in e.input_shapes if s],
            'calls_per_step': e.count / n,
            'ms_per_step': e.self_cpu_time_total / 1e3 / n,
            'share': e.self_cpu_time_total / total} for e in evs[:top]]
    rest = sum(e.self_cpu_time_total for e in evs[top:])
    out.append({'op': '(all other ops)', 'shapes': [], 'calls_per_step': None,
                'ms_per_step': rest / 1e3 / n, 'share': rest / total})
    return out


def pyg_table(args: argparse.Namespace) -> int:
    """Print the side-by-side training-step table against PyTorch Geometric."""
    try:
        import torch_geometric  # noqa: F401
    except ImportError:
        print('PyG side by side: skipped (torch_geometric is not installed)')
        return 0
    literal = not (args.short or args.no_naive)
    print(f'training step vs PyTorch Geometric {torch_geometric.__version__}: '
          f'hybrid_lif_gnn, batch {args.batch}, L={args.locations}, C=2, T={args.steps}, '
          f'K={args.classes}, input rate {args.rate}, {args.precision} '
          + (f'[{", ".join(args.model_arg)}] ' if getattr(args, 'model_arg', None) else '') +
          f'(the literal loop: fp32); {torch.get_num_threads()} threads; clock: '
          f'{"process CPU time" if args.clock == "cpu" else "wall time"}')
    rows = pyg_side_by_side(args, literal=literal)
    head = (f'{"variant":<52} {"n":>3} {"p50 ms/step":>12} {"p99 ms/step":>12} '
            f'{"x ours (p50)":>12}')
    print(head)
    print('-' * len(head))
    for r in rows:
        print(f'{r["variant"]:<52} {r["n"]:>3} {r["p50_s"] * 1e3:>12.1f} '
              f'{r["p99_s"] * 1e3:>12.1f} {r["ratio"]:>11.2f}x', flush=True)
    for b in rows[0].get('breakdown', []):
        print(f'  {b["share"] * 100:5.1f} % {b["ms_per_step"]:7.2f} ms/step  {b["op"]:<28} '
              f'{" x ".join(str(tuple(s)) for s in b["shapes"][:3])}')
    print('one Adam step: forward + MSE loss + backward; outputs of every variant checked '
          'equal to ours in float64 first; PyG variant = the same model with its TAGConv '
          'layers replaced by torch_geometric.nn.TAGConv on a batched disjoint graph '
          '(gcn_norm per call); literal loop = the reference code structure (Python loop '
          'over T and L, one PyG TAGConv call per step)')
    if getattr(args, 'json', None):
        import json
        import os
        from pathlib import Path
        settings = {k: getattr(args, k) for k in ('batch', 'locations', 'steps', 'classes',
                                                  'rate', 'precision', 'threads', 'clock',
                                                  'pyg_reps', 'naive_reps', 'seed',
                                                  'model_arg', 'breakdown')}
        rec = {'kind': 'bench models: training step vs PyTorch Geometric',
               'model': 'hybrid_lif_gnn', 'settings': settings, 'rows': rows,
               'torch': torch.__version__, 'torch_geometric': torch_geometric.__version__,
               'cpu': (getattr(args, 'precision_choice', None) or {}).get('cpu')
               or platform.processor() or platform.machine(),
               'precision_choice': getattr(args, 'precision_choice', None),
               'torch_cpu_capability': torch.backends.cpu.get_cpu_capability(),
               'cpu_count': os.cpu_count(), 'load_average_end': list(os.getloadavg()),
               'time_utc': time.strftime('%Y-%m-%d %H:%M', time.gmtime())}
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(rec, indent=1))
    return 0


# --------------------------------------------------------------------------- timing
CLOCK: Callable[[], float] = time.perf_counter


def _median_time(fn: Callable[[], Any], reps: int, warmup: int = 1) -> float:
    for _ in range(warmup):
        fn()
    ts = []
    for _ in range(max(1, reps)):
        t0 = CLOCK()
        fn()
        ts.append(CLOCK() - t0)
    return statistics.median(ts)


def _train_step(model: Any, fwd: Callable[[Tensor], Any], loss_of: Callable[[Any], Tensor],
                params: list[Tensor], x: Tensor, bf16: bool = False,
                ours: bool = True) -> Callable[[], None]:
    """One Adam (amsgrad) step: lsn_ros's optimizer (:func:`lsn_ros.recipe.make_optimizer`,
    fused where torch has it) for ``ours``, torch's default one (the reference code's
    ``optim.Adam``) otherwise."""
    from lsn_ros.recipe import make_optimizer
    params = list(params)
    opt = (make_optimizer(params, {'optimizer': 'adam', 'lr': 1e-4, 'amsgrad': True})
           if ours else torch.optim.Adam(params, lr=1e-4, amsgrad=True))

    def step() -> None:
        opt.zero_grad(set_to_none=True)
        with torch.autocast('cpu', dtype=torch.bfloat16, enabled=bf16):
            loss = loss_of(fwd(x)).float()
        loss.backward()
        opt.step()
    return step


def _scores(out: Any) -> Tensor:
    return out['scores'] if isinstance(out, dict) else out.scores


def _check_equal(model: Any, x: Tensor) -> str:
    m64 = copy.deepcopy(model).double().eval()
    nv = naive_for(m64)
    if nv is None:
        return 'no naive twin'
    fwd, _, _ = nv
    x64 = x.double()
    with torch.no_grad():
        fast = m64(x64)
        slow = fwd(x64)
    if not torch.allclose(_scores(fast), _scores(slow), atol=1e-9, rtol=1e-9):
        raise AssertionError(f'{model.name}: naive and fast outputs differ: '
                             f'{_scores(fast)[0, :5]} vs {_scores(slow)[0, :5]}')
    slow_br = slow if isinstance(slow, dict) else slow.branches
    for k in fast.branches:
        if k in slow_br:
            assert torch.allclose(fast.branches[k], slow_br[k], atol=1e-9), k
    return 'equal (float64)'


def _build(name: str, args: argparse.Namespace) -> Any:
    from lsn_ros.snn.registry import build_model, model_class
    kw: dict[str, Any] = dict(n_locations=args.locations, n_channels=2, n_steps=args.steps,
                              n_classes=args.classes)
    cls = model_class(name)
    try:
        from lsn_ros.snn.lif_gnn import LIFGNN
        is_gnn = issubclass(cls, LIFGNN)
    except ImportError:
        is_gnn = False
    if is_gnn:
        from lsn_ros.data.layout import neutouch
        lay = neutouch(args.locations // 39)
        kw.update(coords=lay.coords.tolist(), taxels_per_finger=lay.taxels_per_finger)
        if getattr(args, 'model_arg', None):
            from lsn_ros.train import parse_model_args
            kw.update(parse_model_args(args.model_arg))
    torch.manual_seed(args.seed)
    return build_model(name, **kw)


def bench_one(name: str, args: argparse.Namespace) -> dict[str, Any]:
    """Time one model (and its naive twin); returns a result row."""
    model = _build(name, args)
    g = torch.Generator().manual_seed(args.seed)
    n, L, T = args.batch, args.locations, args.steps
    x = (torch.rand(n, L, 2, T, generator=g) < args.rate).float()
    y = torch.randint(0, args.classes, (n,), generator=g)
    row: dict[str, Any] = {'model': name}
    nv = None if args.no_naive else naive_for(model, args.rebuild_graphs)
    row['check'] = ('skipped' if args.no_check or nv is None else
                    _check_equal(model, x[:2]))
    model.train()
    step = _train_step(model, model, lambda o: model.loss(o, y), list(model.parameters()), x,
                       bf16=args.precision == 'bf16')
    row['train_s'] = _median_time(step, args.reps)
    model.eval()
    x1 = x[:1]
    with torch.no_grad():
        row['infer_s'] = _median_time(lambda: model(x1), args.reps)
    from lsn_ros.snn.base import TactileModel
    if type(model).streamer is not TactileModel.streamer and not args.no_stream:
        # incremental streamer: mean ms per bin over the first / last 25 bins of a window
        st = model.streamer(1)
        st.step(x1[..., 0])
        st.reset()
        per = []
        with torch.no_grad():
            for t in range(T):
                t0 = CLOCK()
                st.step(x1[..., t])
                per.append(CLOCK() - t0)
        k = min(25, T)
        row['bin_first_s'] = statistics.mean(per[:k])
        row['bin_last_s'] = statistics.mean(per[-k:])
    if nv is not None:
        fwd, owner, note = nv
        row['naive'] = note
        target = torch.nn.functional.one_hot(y, args.classes).float()

        def nloss(o: Any) -> Tensor:
            if isinstance(o, dict):
                return torch.nn.functional.mse_loss(o['scores'], target)
            return model.loss(o, y)
        params = list(owner.parameters())
        nstep = _train_step(model, fwd, nloss, params, x, ours=False)
        row['naive_train_s'] = _median_time(nstep, args.naive_reps, warmup=0)
        with torch.no_grad():
            row['naive_infer_s'] = _median_time(lambda: fwd(x1), args.naive_reps, warmup=1)
    return row


def _default_models() -> list[str]:
    from lsn_ros.snn.registry import model_names
    names = model_names()
    extra = [n for n in names if n not in DEFAULT_MODELS]
    return [n for n in DEFAULT_MODELS if n in names] + extra


def cpu_line(choice: Any) -> str:
    """The CPU's name, the features the precision choice used and the choice."""
    from lsn_ros.recipe import NATIVE_BF16_FLAGS, cpu_info
    info = cpu_info()
    feats = ', '.join(choice.features) or f'none of {", ".join(NATIVE_BF16_FLAGS)}'
    return (f'CPU: {info.model} ({platform.machine()}, torch kernels '
            f'{torch.backends.cpu.get_cpu_capability()}); native bf16 features ({info.source}):'
            f' {feats}; precision {choice.precision} ({choice.reason})')


def _setup(args: argparse.Namespace) -> None:
    """Process-wide settings of a bench run: torch threads, the precision choice (into
    ``args.precision`` / ``args.precision_choice``, the CPU line printed), the clock
    (:data:`CLOCK`), the Python neuron loops with ``--no-native`` and ``--short``'s
    reductions (T <= 12, 3 PyG reps, PyG table only)."""
    global CLOCK
    if args.threads:
        torch.set_num_threads(args.threads)
    from lsn_ros.recipe import choose_precision
    choice = choose_precision(args.precision, 'cpu')
    args.precision, args.precision_choice = choice.precision, choice.to_dict()
    print(cpu_line(choice))
    CLOCK = time.process_time if args.clock == 'cpu' else time.perf_counter
    from lsn_ros.snn import native
    if args.no_native:
        native.usable = lambda *t: False  # this process only: every fast path's Python loop
    if args.short:
        args.steps, args.pyg_reps, args.pyg_only = min(args.steps, 12), 3, True


def _print_header(args: argparse.Namespace) -> None:
    """The main table's settings lines and column heads."""
    from lsn_ros.snn import native
    print(f'lsn-ros bench models: batch {args.batch}, T={args.steps}, L={args.locations}, '
          f'K={args.classes}, input rate {args.rate}'
          + (f' [{", ".join(args.model_arg)}]' if args.model_arg else '') +
          f'; torch {torch.__version__}, '
          f'{torch.get_num_threads()} threads, {platform.processor() or platform.machine()}')
    print(f'reps: fast {args.reps}, naive {args.naive_reps} (median); clock: '
          f'{"process CPU time" if args.clock == "cpu" else "wall time"}; fast training '
          f'step in {args.precision}')
    print('fast neuron loops: ' + ('Python (--no-native)' if args.no_native else
                                   native.status()))
    head = (f'{"model":<22} {"train smp/s":>11} {"naive":>9} {"ratio":>7} '
            f'{"infer ms":>9} {"naive":>9} {"ratio":>7} {"bin ms first/last":>17}  check')
    print(head)
    print('-' * len(head))


def _row_line(name: str, r: dict[str, Any], batch: int) -> str:
    """One model's row of the main table from its :func:`bench_one` result (``-`` for
    what was not measured)."""
    sps = batch / r['train_s']
    line = f'{name:<22} {sps:>11.2f} '
    if 'naive_train_s' in r:
        nsps = batch / r['naive_train_s']
        line += f'{nsps:>9.3f} {sps / nsps:>6.1f}x '
    else:
        line += f'{"-":>9} {"-":>7} '
    line += f'{r["infer_s"] * 1e3:>9.2f} '
    if 'naive_infer_s' in r:
        line += (f'{r["naive_infer_s"] * 1e3:>9.1f} '
                 f'{r["naive_infer_s"] / r["infer_s"]:>6.1f}x')
    else:
        line += f'{"-":>9} {"-":>7}'
    if 'bin_first_s' in r:
        line += f' {r["bin_first_s"] * 1e3:>8.2f}/{r["bin_last_s"] * 1e3:<8.2f}'
    else:
        line += f' {"-":>17}'
    return line + f'  {r["check"]}'


def run(args: argparse.Namespace) -> int:
    _setup(args)
    names = args.models or _default_models()
    if args.slip_only:
        return slip_table(args)
    if args.pyg_only:
        return pyg_table(args)
    _print_header(args)
    rows = []
    for name in names:
        r = bench_one(name, args)
        rows.append(r)
        print(_row_line(name, r, args.batch), flush=True)
    notes = sorted({r['naive'] for r in rows if 'naive' in r})
    if notes:
        print('naive references: ' + '; '.join(notes))
    print('train: Adam step on a batch (forward + loss + backward); infer: one sample, no '
          'grad; bin ms: incremental streamer, one sample, mean over the first / last 25 '
          'bins of a window (flat = per-bin cost does not grow with T)')
    if not args.no_pyg:
        print()
        pyg_table(args)
    if not args.no_slip:
        print()
        slip_table(args)
    return 0


# --------------------------------------------------------------------------- slip streaming
def _pcts(ts: list[float]) -> tuple[float, float]:
    """``(p50, p99)`` in ms."""
    import numpy as np
    a = np.asarray(ts) * 1e3
    return float(np.percentile(a, 50)), float(np.percentile(a, 99))


def slip_stream_cost(model: Any, *, rate: float = 0.05, windows: int = 4, stride: int = 10,
                     events_per_packet: int = 200, seed: int = 0) -> dict[str, Any]:
    """Streaming cost of ``model`` in the slip configuration, the way
    :class:`lsn_ros.engine.SlipEngine` runs it (decision ``'stream'``).

    * ``bin``: one streamer fed one bin (``update()``; ``step()`` for streamers without
      the lazy split) - what every 1 ms bin costs per streamer;
    * ``decision``: the bin that ends in a decision: both staggered streamers fed, then
      the running output (e.g. the location scan) of the older one;
    * ``eager_bin``: one ``step()`` (update + running output) - what every bin cost
      before the lazy streamers;
    * ``engine``: ``SlipEngine.push`` of a 1 ms packet of ``events_per_packet`` events
      that ends in a decision (binning + model + policy), in process.

    Returns:
        ``{name: (p50_ms, p99_ms)}`` and ``'n'`` sample counts.
    """
    import numpy as np
    from lsn_ros import engine as eng
    from lsn_ros.data.binning import BinningConfig
    from msg_adapters.events import make_events
    model = model.eval()
    T, L, C = model.n_steps, model.n_locations, model.n_channels
    g = torch.Generator().manual_seed(seed)
    x = (torch.rand(windows, 1, L, C, T, generator=g) < rate).float()
    sts = [model.streamer(1), model.streamer(1)]
    with torch.no_grad():
        sts[0].step(x[0, ..., 0])       # first-call costs out of the way
        sts[0].reset()
        bins, decs, eager = [], [], []
        half = T // 2
        for w in range(windows):
            for t in range(T):
                frame, frame2 = x[w, ..., t], x[w, ..., (t + half) % T]
                if t == 0:
                    sts[0].reset()
                if t == half:
                    sts[1].reset()
                t0 = CLOCK()
                sts[0].update(frame)
                t1 = CLOCK()
                sts[1].update(frame2)
                if (t + 1) % stride == 0 and (w > 0 or t >= half):
                    sts[0].output()
                    decs.append(CLOCK() - t0)
                bins.append(t1 - t0)
        st = model.streamer(1)
        for w in range(windows):
            st.reset()
            for t in range(T):
                t0 = CLOCK()
                st.step(x[w, ..., t])
                eager.append(CLOCK() - t0)
    # the engine on a live-like stream: 1 ms packets of random events
    bin_ns = 1_000_000
    cfg = BinningConfig(0.001, threshold=0, n_bins=T, n_taxels=L)
    se = eng.SlipEngine(model, ['stable', 'slip'], cfg, stride=stride)
    rng = np.random.default_rng(seed)
    t_base = 1_000_000_000
    packets = []
    for k in range(windows * T):
        t = t_base + k * bin_ns + np.sort(rng.integers(0, bin_ns, events_per_packet))
        packets.append(make_events(t, rng.integers(0, L, events_per_packet),
                                   rng.integers(0, C, events_per_packet)))
    engine_dec = []
    with torch.no_grad():
        for k, pk in enumerate(packets):
            t0 = CLOCK()
            d = se.push(pk, t_base if k == 0 else None)
            dt = CLOCK() - t0
            if d:
                engine_dec.append(dt)
    return {'bin': _pcts(bins), 'decision': _pcts(decs), 'eager_bin': _pcts(eager),
            'engine': _pcts(engine_dec) if engine_dec else (float('nan'),) * 2,
            'n': {'bin': len(bins), 'decision': len(decs), 'eager_bin': len(eager),
                  'engine': len(engine_dec)}}


def _build_slip(name: str, seed: int) -> Any:
    from lsn_ros.snn.registry import build_model, model_class
    from lsn_ros.snn.lif_gnn import LIFGNN
    kw: dict[str, Any] = dict(SLIP_CONFIG)
    if issubclass(model_class(name), LIFGNN):
        from lsn_ros.data.layout import neutouch
        lay = neutouch(2)
        kw.update(coords=lay.coords.tolist(), taxels_per_finger=lay.taxels_per_finger)
    torch.manual_seed(seed)
    return build_model(name, **kw)


def slip_table(args: argparse.Namespace) -> int:
    """Print the slip streaming table (per-bin and per-decision cost, p50 / p99)."""
    if args.threads:
        torch.set_num_threads(args.threads)
    from lsn_ros.snn import native
    c = SLIP_CONFIG
    print(f'slip streaming: L={c["n_locations"]} taxels x C={c["n_channels"]}, '
          f'T={c["n_steps"]} bins of 1 ms, K={c["n_classes"]}, decision every '
          f'{args.stride} bins, 2 staggered streamers (SlipEngine decision=stream), '
          f'input rate {args.rate}; {torch.get_num_threads()} threads; clock: '
          f'{"process CPU time" if args.clock == "cpu" else "wall time"}; neuron loops: '
          + ('Python (--no-native)' if args.no_native else native.status()))
    head = (f'{"model":<16} {"bin ms p50/p99":>16} {"decision ms p50/p99":>20} '
            f'{"engine pkt ms p50/p99":>22} {"eager bin ms p50/p99":>21}')
    print(head)
    print('-' * len(head))
    for name in args.slip_models:
        r = slip_stream_cost(_build_slip(name, args.seed), rate=args.rate,
                             windows=args.slip_windows, stride=args.stride, seed=args.seed)
        cell = lambda k, w: f'{r[k][0]:.3f}/{r[k][1]:.3f}'.rjust(w)  # noqa: E731
        print(f'{name:<16} {cell("bin", 16)} {cell("decision", 20)} {cell("engine", 22)} '
              f'{cell("eager_bin", 21)}', flush=True)
    print('bin: one streamer fed one bin (lazy update); decision: the bin that ends in a '
          'decision (both streamers fed + the running output of one); engine pkt: '
          'SlipEngine.push of a 1 ms packet of 200 events that ends in a decision '
          '(binning + model + policy, in process); eager bin: update + running output '
          'at every bin (the streamers before the lazy split)')
    return 0
