"""``lsn_ros.snn.energy``: SynOps / energy table against hand counts on toy networks."""
from __future__ import annotations

import math

import pytest
import torch

from lsn_ros.snn.energy import E_AC_PJ, E_MAC_PJ, format_table, synops_table
from lsn_ros.snn.registry import build_model


def _toy_mlp():
    torch.manual_seed(0)
    m = build_model('tactile_sgnet_mlp', n_locations=2, n_channels=1, n_steps=4, n_classes=2,
                    conv_channels=1, hidden=[3, 4])
    with torch.no_grad():  # strong positive weights: every layer spikes
        for p in m.parameters():
            p.copy_(p.abs() * 3 + 0.2)
    return m


def test_synops_fc_network_equals_spike_times_fanout_hand_count():
    m = _toy_mlp()
    x = torch.tensor([[[[1., 0., 1., 0.]], [[0., 0., 1., 0.]]],
                      [[[1., 1., 1., 1.]], [[0., 0., 0., 0.]]]])  # (N=2, L=2, C=1, T=4)
    rows = synops_table(m, x)
    by = {r['layer']: r for r in rows}
    with torch.no_grad():
        out = m(x)
    # each presynaptic spike is one AC on every synapse it drives (fan-out = next width)
    n = x.shape[0]
    hand = {'spatial.fc0': x.sum() * 2 / n,
            'spatial.fc1': out.spikes['spatial.fc0'].sum() * 3 / n,
            'spatial.fc2': out.spikes['spatial.fc1'].sum() * 4 / n,
            'spatial.fc3': out.spikes['spatial.fc2'].sum() * 2 / n}
    assert x.sum() == 7  # 3.5 input spikes per sample -> 7 SynOps in fc0
    assert by['spatial.fc0']['synops'] == pytest.approx(7.0)
    for k, v in hand.items():
        assert by[k]['synops'] == pytest.approx(float(v)), k
        assert by[k]['rate'] == 'F1'
    assert out.spikes['spatial.fc2'].sum() > 0
    # ANN: M*C MACs per step: 2*2*4 + 3*2*4 + 4*3*4 + 2*4*4 = 120
    assert by['total']['ann_ops'] == 120
    tot = sum(float(v) for v in hand.values())
    assert by['total']['synops'] == pytest.approx(tot)
    assert by['total']['energy_pJ'] == pytest.approx(tot * 0.9)
    assert by['total']['ann_energy_pJ'] == pytest.approx(120 * 4.6)
    assert by['total']['ratio'] == pytest.approx(120 * 4.6 / (tot * 0.9))
    assert E_MAC_PJ / E_AC_PJ == pytest.approx(5.11, abs=0.01)
    assert 'total' in format_table(rows)


def test_synops_tagconv_location_layer_hand_count():
    # temporal graph over T=3 nodes, sparse: edges 0->1, 1->2; in-degrees (0, 1, 1), so
    # gcn_norm gives Â[1,0] = 0 (deg 0 -> inf -> 0) and Â[2,1] = 1; Â² = Â³ = 0.
    # hops I, Â: 3 + 1 = 4 nonzeros over 3 nodes -> C = C_in * 4/3; M = T * 2 filters = 6
    torch.manual_seed(0)
    m = build_model('temporal_sgnn', n_locations=5, n_channels=1, n_steps=3, n_classes=2,
                    conv_channels=2, hidden=[3, 4])
    x = torch.zeros(1, 5, 1, 3)
    x[0, :2, 0, 0] = 1  # 2 spikes of 15 -> F2 = 2/15
    rows = {r['layer']: r for r in synops_table(m, x)}
    conv = rows['temporal.conv']
    assert conv['rate'] == 'F2' and conv['steps'] == 5
    assert conv['M'] == 6 and conv['C'] == pytest.approx(4 / 3)
    assert conv['F'] == pytest.approx(2 / 15)
    assert conv['synops'] == pytest.approx(6 * 4 / 3 * 2 / 15 * 5)  # = 16/3
    assert conv['ann_ops'] == pytest.approx(6 * 4 / 3 * 5)


def test_recurrent_gnn_counts_macs_and_hybrid_has_branch_totals():
    kw = dict(n_locations=39, n_channels=2, n_steps=10, n_classes=3,
              coords=(torch.rand(39, 2, generator=torch.Generator().manual_seed(0))
                      * 10).tolist())
    torch.manual_seed(0)
    x = (torch.rand(2, 39, 2, 10) < 0.2).float()
    rows = {r['layer']: r for r in synops_table(build_model('hybrid_lif_gnn', **kw), x)}
    assert {'spatial total', 'temporal total', 'total'} <= set(rows)
    assert rows['total']['synops'] == pytest.approx(
        rows['spatial total']['synops'] + rows['temporal total']['synops'])
    rg = {r['layer']: r for r in synops_table(build_model('recurrent_gnn', **kw), x)}
    # first layer sees spikes (ACs); the rest carry real values (MACs, ratio 1)
    assert rg['spatial.fc1']['ratio'] == pytest.approx(1.0)
    assert math.isnan(rg['spatial.fc1']['synops'])
    assert rows['total']['ratio'] > rg['total']['ratio']
