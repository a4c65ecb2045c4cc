"""End to end: the shipped default models (``models/``): each loads, fits its task, runs one
live step through the engine, has a model card, and all of them stay within 10 MB."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from lsn_ros import engine as eng
from lsn_ros import serving
from lsn_ros import resources
from lsn_ros.checkpoint import load_checkpoint

ROOT = Path(__file__).resolve().parent.parent
MODELS = ROOT / 'models'


def _card_meta(path: Path) -> dict:
    text = path.read_text()
    assert text.startswith('---\n'), f'{path.name}: no front matter'
    return json.loads(text.split('---\n')[1])


@pytest.mark.parametrize('task', ['objects', 'slip'])
def test_default_model_loads_and_runs_one_step(task, monkeypatch):
    monkeypatch.delenv('LSN_ROS_MODELS', raising=False)
    path = serving.resolve_checkpoint('', task)
    assert Path(path).parent == resources.models_dir()
    ck = serving.load_for_sensor(path)
    L = ck.layout.n_locations
    assert ck.model.n_locations == L == ck.binning.n_taxels
    rng = np.random.default_rng(0)
    from msg_adapters.events import make_events
    bin_ns = ck.binning.bin_ns
    t0 = 10**9
    n = 400
    ev = make_events(t0 + np.sort(rng.integers(0, 3 * bin_ns, n)), rng.integers(0, L, n),
                     rng.integers(0, 2, n))
    if task == 'objects':
        e = eng.ClassifierEngine(ck.model, ck.classes, ck.binning)
        e.start(t0)
        decs = e.push(ev)
        assert len(decs) == 2 and decs[-1].label in ck.classes
        assert np.isfinite(decs[-1].scores).all() and decs[-1].scores.shape == \
            (len(ck.classes),)
    else:
        e = eng.SlipEngine(ck.model, ck.classes, ck.binning, stride=1)
        assert ck.classes[e.slip_index] in eng.SLIP_CLASS_NAMES
        assert ck.model.n_steps == 40 and ck.binning.bin_duration_s == pytest.approx(1e-3)
        frames = torch.zeros(1, L, 2)
        out = ck.model.streamer(1).step(frames)
        assert out.scores.shape == (1, len(ck.classes))
        assert e.push(ev, t0) == [], 'fewer than W/2 bins: no decision yet'


@pytest.mark.parametrize('task', ['objects', 'slip'])
def test_model_card_describes_the_checkpoint(task):
    meta = _card_meta(MODELS / f'{task}.md')
    ck = load_checkpoint(MODELS / f'{task}.pt')
    assert meta['task'] == task and meta['classes'] == ck.classes
    assert meta['model'] == ck.model.config['name']
    assert meta['binning']['bin_duration_s'] == ck.binning.bin_duration_s
    assert meta['binning']['n_bins'] == ck.model.n_steps
    acc = meta['heldout_synthetic_accuracy']
    assert 1.0 / len(ck.classes) < acc <= 1.0, 'held-out accuracy above chance'
    assert meta['data']['train_seed'] != meta['data']['test_seed']


def test_shipped_models_fit_the_size_budget():
    files = [f for f in MODELS.iterdir() if f.is_file()]
    assert {'objects.pt', 'slip.pt', 'objects.md', 'slip.md'} <= {f.name for f in files}
    assert sum(f.stat().st_size for f in files) <= 10 * 2**20
