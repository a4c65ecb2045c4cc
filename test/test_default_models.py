"""``lsn_ros.default_models.make_portable``: a shipped checkpoint's provenance loses this
machine's paths and host, the weights stay; generated sources (no path) stay as they are."""
from __future__ import annotations

import torch

from lsn_ros.checkpoint import load_checkpoint, save_checkpoint
from lsn_ros.data.binning import BinningConfig
from lsn_ros.data.layout import neutouch
from lsn_ros.default_models import make_portable
from lsn_ros.snn import registry


def _checkpoint(path, sources):
    torch.manual_seed(0)
    model = registry.build_model('hybrid_srm_fc', n_locations=39, n_channels=2, n_steps=10,
                                 n_classes=2, hidden=8)
    save_checkpoint(path, model=model, classes=['slip', 'stable'],
                    binning=BinningConfig(0.001, n_bins=10), layout=neutouch(1),
                    provenance={'sources': sources, 'host': 'box-7', 'seed': 3,
                                'command': 'scripts/x.py --out /tmp/lsn_a1/m --keep /home/u/k'})
    return model


def test_paths_and_host_go_the_rest_stays(tmp_path):
    bag = {'path': '/tmp/lsn_work_x/slip_train', 'sha256': 'ab12'}
    generated = {'generator': 'lsn_ros.data.synth.generate_slip', 'seed': 1, 'episodes': [0]}
    path = tmp_path / 'slip.pt'
    model = _checkpoint(path, [bag, generated])
    make_portable(path)
    ck = load_checkpoint(path)
    prov = ck.provenance
    assert prov['sources'] == [{'path': 'synthetic/slip_train', 'sha256': 'ab12'}, generated]
    assert prov['command'] == 'scripts/x.py --out <tmp> --keep <tmp>'
    assert 'host' not in prov and prov['seed'] == 3
    for k, v in model.state_dict().items():
        assert torch.equal(ck.model.state_dict()[k], v), k
    other = tmp_path / 'early.pt'
    _checkpoint(other, [bag])
    make_portable(other, rename_sources=False)
    assert load_checkpoint(other).provenance['sources'] == [bag]
