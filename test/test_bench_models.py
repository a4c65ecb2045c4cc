"""``lsn_ros.bench.models``: ``lsn-ros bench models``: the side-by-side training step against
PyTorch Geometric (the PyG variant computes what ours does, forward and backward; the row exists
and its ratio is finite), in quick mode."""
from __future__ import annotations

import math
import re

import pytest
import torch

from lsn_ros.snn.registry import build_model

pytest.importorskip('torch_geometric')


def _model(name, fingers=1, T=10, **kw):
    from lsn_ros.data.layout import neutouch
    lay = neutouch(fingers)
    torch.manual_seed(0)
    m = build_model(name, n_locations=39 * fingers, n_channels=2, n_steps=T, n_classes=4,
                    coords=lay.coords.tolist(), taxels_per_finger=lay.taxels_per_finger,
                    **kw)
    with torch.no_grad():  # livelier weights: every layer spikes, gradients flow
        for p in m.parameters():
            p.mul_(3.0)
    return m.double()


@pytest.mark.parametrize('name,fingers,kw', [
    ('hybrid_lif_gnn', 1, {}),
    ('hybrid_lif_gnn', 2, {'finger_layout': 'stacked', 'temporal_graph': 'dense'}),
    ('hybrid_lif_gnn', 2, {}),
    ('tactile_sgnet', 1, {}),
    ('temporal_sgnn', 1, {'location_order': 'arch'}),
])
def test_pyg_variant_equals_ours_forward_and_backward(name, fingers, kw):
    from lsn_ros.bench.models import PygTAGConv, pyg_variant
    m = _model(name, fingers, **kw)
    pyg = pyg_variant(m)
    convs = [n for n in ('s_conv', 't_conv') if hasattr(m, n)]
    assert convs and all(isinstance(getattr(pyg, n), PygTAGConv) for n in convs)
    g = torch.Generator().manual_seed(1)
    x = (torch.rand(3, m.n_locations, 2, m.n_steps, generator=g) < 0.3).double()
    y = torch.tensor([0, 1, 3])
    outs = []
    for mm in (m, pyg):
        mm.train()
        mm.zero_grad()
        out = mm(x)
        mm.loss(out, y).backward()
        outs.append(out)
    assert outs[0].scores.abs().sum() > 0
    assert torch.allclose(outs[0].scores, outs[1].scores, atol=1e-10)
    for k in outs[0].spikes:
        assert torch.equal(outs[0].spikes[k], outs[1].spikes[k]), k
    # the same gradients: FC layers by name, TAGConv hop filters k as PyG's lins[k]
    theirs = dict(pyg.named_parameters())
    fcs = [(k, p) for k, p in m.named_parameters()
           if not any(k.startswith(c + '.') for c in convs)]
    assert {k for k, _ in fcs} < set(theirs)
    for k, p in fcs:
        assert torch.allclose(p.grad, theirs[k].grad, atol=1e-10), k
    assert all(p.grad.abs().sum() > 0 for k, p in fcs if k.endswith('fc1.weight'))
    for c in convs:
        dense, ref = getattr(m, c), getattr(pyg, c).conv
        want = torch.cat([lin.weight.grad for lin in ref.lins], dim=1)
        assert dense.lin.weight.grad.abs().sum() > 0
        assert torch.allclose(dense.lin.weight.grad, want, atol=1e-10), c
        assert torch.allclose(dense.lin.bias.grad, ref.bias.grad, atol=1e-10), c


def test_bench_models_short_prints_the_pyg_row_with_a_finite_ratio(capsys, tmp_path):
    import json
    from lsn_ros.cli import main
    assert main(['bench', 'models', '--short', '--json', str(tmp_path / 'pyg.json')]) == 0
    out = capsys.readouterr().out
    assert 'training step vs PyTorch Geometric' in out
    rows = {}
    for line in out.splitlines():
        m = re.match(r'(.+?)\s+(\d+)\s+([\d.]+)\s+([\d.]+)\s+([\d.]+)x$', line)
        if m:
            rows[m.group(1).strip()] = [float(v) for v in m.groups()[1:]]
    ours = rows['lsn_ros hybrid_lif_gnn (DenseTAGConv)']
    pyg = rows['same model, torch_geometric TAGConv']
    assert ours[-1] == 1.0 and ours[0] == 3
    n, p50, p99, ratio = pyg
    assert n == 3 and 0 < p50 <= p99 and math.isfinite(ratio) and ratio > 0
    assert 'slip streaming' not in out  # quick mode: the PyG table only
    rec = json.loads((tmp_path / 'pyg.json').read_text())
    assert [r['variant'] for r in rec['rows']] == list(rows)
    assert rec['rows'][1]['ratio'] == pytest.approx(ratio, abs=0.01)
    assert rec['settings']['steps'] == 12 and rec['settings']['batch'] == 8


def test_bench_models_breakdown_names_where_our_step_goes(tmp_path):
    """--breakdown N: the N costliest ops of our step (profiled), then the rest; the
    shares add up to the whole profile and the LIF kernels and the FC products are in it."""
    import json
    from lsn_ros.cli import main
    out = tmp_path / 'pyg.json'
    assert main(['bench', 'models', '--short', '--breakdown', '8', '--json', str(out)]) == 0
    rec = json.loads(out.read_text())
    b = rec['rows'][0]['breakdown']
    assert len(b) == 9 and b[-1]['op'] == '(all other ops)'
    assert sum(r['share'] for r in b) == pytest.approx(1.0, abs=1e-6)
    assert all(r['ms_per_step'] >= 0 for r in b)
    assert [r['ms_per_step'] for r in b[:-1]] == sorted((r['ms_per_step'] for r in b[:-1]),
                                                        reverse=True)
    ops = {r['op'] for r in b}
    assert ops & {'aten::mm', 'aten::addmm'}
    assert 'breakdown' not in rec['rows'][1] and rec['settings']['breakdown'] == 8
