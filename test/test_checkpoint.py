"""``lsn_ros.checkpoint``: checkpoint integrity: content hash of every tensor, NaN/Inf weights,
damaged or hand-edited config blocks, bags changed since training, stale temp files of a killed
save, and an engine that names no class from non-finite scores.

Every refusal is checked where a user meets it: ``lsn-ros eval`` and the node start-up run
as real processes (exit 2, exactly one stderr line, no traceback).
"""
from __future__ import annotations

import os
from pathlib import Path
import random
import shutil
import signal
import struct
import subprocess
import sys
import time
import zipfile

import numpy as np
import pytest
import torch

from lsn_ros import checkpoint as ckpt_mod
from lsn_ros import engine as eng
from lsn_ros import serving
from lsn_ros import resources, rosenv
from lsn_ros.checkpoint import (CheckpointError, load_checkpoint, read_raw,
                                save_checkpoint)
from lsn_ros.data.binning import BinningConfig
from lsn_ros.data.layout import SensorLayout
from lsn_ros.snn import registry
from msg_adapters.events import make_events

ROOT = Path(__file__).resolve().parent.parent
MODELS = resources.models_dir()
HASH_MSG = 'weights do not match their stored hash (damaged or edited): retrain or restore it'


def _toy_layout(n: int) -> SensorLayout:
    return SensorLayout(name=f'toy-{n}', coords=np.stack([np.arange(n), np.zeros(n)], 1)
                        .astype(float), fingers=1, taxels_per_finger=n)


def _logreg(n_classes: int = 3, seed: int = 0, L: int = 12, T: int = 16):
    torch.manual_seed(seed)
    return registry.build_model('logreg', n_locations=L, n_channels=2, n_steps=T,
                                n_classes=n_classes).eval()


def _tensor_records(path: Path) -> list[tuple[int, int]]:
    """(offset, size) in the file of every tensor storage torch.save wrote (uncompressed
    zip records ``<archive>/data/<key>``)."""
    out = []
    with zipfile.ZipFile(path) as zf, open(path, 'rb') as fh:
        for zi in zf.infolist():
            if '/data/' not in zi.filename or zi.file_size == 0:
                continue
            assert zi.compress_type == zipfile.ZIP_STORED
            fh.seek(zi.header_offset)
            n, m = struct.unpack('<HH', fh.read(30)[26:30])
            out.append((zi.header_offset + 30 + n + m, zi.file_size))
    return out


def _flip_bit(src: Path, dst: Path, offset: int, bit: int) -> None:
    shutil.copyfile(src, dst)
    with open(dst, 'r+b') as fh:
        fh.seek(offset)
        b = fh.read(1)[0]
        fh.seek(offset)
        fh.write(bytes([b ^ (1 << bit)]))


def _resave_raw(raw: dict, path: Path) -> Path:
    """Write a (hand-edited) raw checkpoint dict as torch.save would (no new hash)."""
    raw = {k: v for k, v in raw.items() if k != 'integrity_verified'}
    torch.save(raw, path)
    return path


@pytest.fixture(scope='module')
def trained_ckpt(tmp_path_factory) -> Path:
    """The shipped objects model plus an optimiser state (train_state), saved through
    save_checkpoint: its hash covers both."""
    ck = load_checkpoint(MODELS / 'objects.pt')
    opt = torch.optim.Adam(ck.model.parameters(), lr=1e-3)
    for p in ck.model.parameters():
        p.grad = torch.ones_like(p)
    opt.step()
    path = tmp_path_factory.mktemp('ck') / 'objects_state.pt'
    save_checkpoint(path, model=ck.model, classes=ck.classes, binning=ck.binning,
                    layout=ck.layout, provenance=ck.provenance,
                    train_state={'optimizer': opt.state_dict(), 'epoch': 1,
                                 'rng': torch.get_rng_state()})
    return path


# --------------------------------------------------------------------------- content hash
def test_thirty_single_bit_flips_inside_tensor_bytes_are_all_refused(trained_ckpt, tmp_path):
    """Each flip still unpickles (torch checks nothing) into different tensors; the stored
    hash refuses every one, and the undamaged file beside them loads unchanged."""
    raw0 = read_raw(trained_ckpt)
    assert raw0['integrity_verified'] and raw0['integrity']['n_tensors'] > \
        len(raw0['state_dict'])  # state_dict + optimiser moments + RNG state
    recs = _tensor_records(trained_ckpt)
    assert len(recs) == raw0['integrity']['n_tensors']
    total = sum(size for _, size in recs)
    rng = random.Random(13)
    for i in range(30):
        k = rng.randrange(total)
        for off, size in recs:
            if k < size:
                break
            k -= size
        bad = tmp_path / f'flip{i}.pt'
        _flip_bit(trained_ckpt, bad, off + k, rng.randrange(8))
        damaged = torch.load(bad, map_location='cpu', weights_only=True)
        assert ckpt_mod.tensor_digest(damaged)[0] != raw0['integrity']['tensors_sha256']
        with pytest.raises(CheckpointError) as ei:
            read_raw(bad)
        assert str(ei.value) == f'{bad}: {HASH_MSG}'
        with pytest.raises(CheckpointError, match='do not match their stored hash'):
            load_checkpoint(bad)
    ck = load_checkpoint(trained_ckpt)
    assert all(torch.equal(ck.model.state_dict()[k], v) for k, v in raw0['state_dict'].items())


def test_an_edited_optimiser_tensor_is_refused_when_resuming(trained_ckpt, tmp_path):
    raw = torch.load(trained_ckpt, weights_only=True)
    st = raw['train_state']['optimizer']['state']
    st[0]['exp_avg'][0] += 1e-3
    bad = _resave_raw(raw, tmp_path / 'edited.pt')
    with pytest.raises(CheckpointError, match='do not match their stored hash'):
        read_raw(bad)


def test_a_stripped_hash_is_refused_and_a_legacy_file_warns_once(trained_ckpt, tmp_path,
                                                                 caplog, capsys):
    raw = torch.load(trained_ckpt, weights_only=True)
    del raw['integrity']
    stripped = _resave_raw(raw, tmp_path / 'stripped.pt')
    with pytest.raises(CheckpointError, match=r'stripped\.pt: the content hash of its '
                                              r'weights is missing'):
        read_raw(stripped)
    raw['format_version'] = 1  # as saved before the hash existed
    legacy = _resave_raw(raw, tmp_path / 'legacy.pt')
    with caplog.at_level('WARNING', logger='lsn_ros.checkpoint'):
        ck = load_checkpoint(legacy)
        load_checkpoint(legacy)
    lines = [r.getMessage() for r in caplog.records if 'content hash' in r.getMessage()]
    assert len(lines) == 1 and lines[0].startswith(f'{legacy}: saved without a content hash')
    assert lines[0].endswith(f'`lsn-ros checkpoint reseal {legacy}`')
    assert ck.meta['integrity_verified'] is False
    from lsn_ros.cli import main
    capsys.readouterr()
    assert main(['checkpoint', 'verify', str(legacy), str(stripped)]) == 2
    out, err = capsys.readouterr()
    assert out == f'{legacy}: ok (no hashed tensors)\n'
    assert err == (f'lsn-ros checkpoint verify: error: {stripped}: the content hash of its '
                   'weights is missing or malformed (damaged or edited): retrain or restore '
                   'it\n')
    # reseal: the normal save path, same tensors and config, now hashed
    assert main(['checkpoint', 'reseal', str(legacy)]) == 0
    new = read_raw(legacy)
    assert new['integrity_verified'] and new['format_version'] == ckpt_mod.FORMAT_VERSION
    for key in ('model', 'classes', 'binning', 'layout', 'provenance'):
        assert new[key] == raw[key]
    assert all(torch.equal(new['state_dict'][k], v) for k, v in raw['state_dict'].items())
    assert ckpt_mod.tensor_digest(new)[0] == ckpt_mod.tensor_digest(raw)[0]


def test_digest_covers_key_dtype_shape_and_bytes_not_strides():
    x = torch.arange(12, dtype=torch.float32).reshape(3, 4)

    def d(sd, ts=None):
        return ckpt_mod.tensor_digest({'state_dict': sd, 'train_state': ts})[0]
    base = d({'w': x})
    variants = [d({'w': x.reshape(4, 3)}),                 # same bytes, other shape
                d({'w': x.reshape(12)}),
                d({'w': x.to(torch.int32)}),               # other dtype
                d({'v': x}),                               # other key
                d({'w': x}, {'optimizer': {'m': torch.zeros(1)}}),  # train_state counted
                d({'w': x.clone().index_put_((torch.tensor([0]), torch.tensor([0])),
                                             torch.tensor(1e-7))})]  # one value
    assert len({base, *variants}) == len(variants) + 1
    assert d({'w': x.t().contiguous().t()}) == base  # strides/storage do not matter
    assert d({'w': x[:, :2]}) == d({'w': x[:, :2].clone()})


@pytest.mark.parametrize('name', ['objects.pt', 'slip.pt'])
def test_shipped_models_carry_a_verified_hash(name):
    raw = read_raw(MODELS / name)
    assert raw['format_version'] == 2 and raw['integrity_verified']
    assert raw['integrity']['n_tensors'] == len(raw['state_dict'])


# --------------------------------------------------------------------------- NaN / config
def _nan_ckpt(tmp_path: Path, value: float = float('nan')) -> Path:
    """The shipped objects model with one non-finite weight and a hash that matches it
    (as another tool would write it): only the finite check can refuse it."""
    raw = torch.load(MODELS / 'objects.pt', map_location='cpu', weights_only=True)
    next(iter(raw['state_dict'].values())).view(-1)[3] = value
    raw['integrity'] = ckpt_mod.integrity_block(raw)
    return _resave_raw(raw, tmp_path / 'nan.pt')


def test_save_refuses_non_finite_weights_and_writes_nothing(tmp_path):
    ck = load_checkpoint(MODELS / 'objects.pt')
    with torch.no_grad():
        next(iter(ck.model.parameters())).view(-1)[0] = float('nan')
    dst = tmp_path / 'diverged.pt'
    with pytest.raises(CheckpointError, match=r"diverged\.pt: not saved: weights hold "
                                              r"NaN/Inf values \(1 in 'tsrm\.fc1\.weight'\)"):
        save_checkpoint(dst, model=ck.model, classes=ck.classes, binning=ck.binning,
                        layout=ck.layout)
    assert not list(tmp_path.iterdir())


@pytest.mark.parametrize('value', [float('nan'), float('inf'), float('-inf')])
def test_non_finite_weights_are_refused(tmp_path, value):
    path = _nan_ckpt(tmp_path, value)
    with pytest.raises(CheckpointError) as ei:
        load_checkpoint(path)
    msg = str(ei.value)
    assert msg.startswith(f'{path}: weights hold NaN/Inf values (1 in ') and \
        'retrain or restore it' in msg and '\n' not in msg
    with pytest.raises(CheckpointError, match='NaN/Inf'):
        serving.load_for_sensor(str(path), task='objects')


def _edit(field: str):
    def do(raw: dict) -> None:
        if field == 'unknown_kwarg':
            raw['model']['kwargs']['dropout'] = 0.5
        elif field == 'model_list':
            raw['model'] = [raw['model']['name'], raw['model']['kwargs']]
        elif field == 'kwargs_null':
            raw['model']['kwargs'] = None
        elif field == 'classes_int':
            raw['classes'] = 10
        elif field == 'layout_string':
            raw['layout'] = 'neutouch-2f'
        elif field == 'binning_null':
            raw['binning'] = None
        elif field == 'n_steps_str':
            raw['model']['kwargs']['n_steps'] = '200'
        elif field == 'bin_duration_str':
            raw['binning']['bin_duration_s'] = '0.02'
    return do


#: hand edit -> the field the one-line refusal names
CONFIG_CASES = {
    'unknown_kwarg': "'model.kwargs.dropout' is not a parameter of model 'hybrid_srm_fc'",
    'model_list': "'model' is list",
    'kwargs_null': "'model.kwargs' is null",
    'classes_int': "'classes' is int 10",
    'layout_string': "'layout' is str 'neutouch-2f'",
    'binning_null': "'binning' is null",
    'n_steps_str': "'model.kwargs.n_steps' is str '200'",
    'bin_duration_str': "'binning.bin_duration_s' is str '0.02'",
}


#: the config and weight faults, run through real processes
SUBPROCESS_CASES = ('unknown_kwarg', 'model_list', 'kwargs_null', 'classes_int',
                    'layout_string', 'binning_null', 'nan_weights')


@pytest.fixture(scope='module')
def edited_ckpts(tmp_path_factory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp('edited')
    out = {}
    for case in CONFIG_CASES:
        raw = torch.load(MODELS / 'objects.pt', map_location='cpu', weights_only=True)
        _edit(case)(raw)
        out[case] = _resave_raw(raw, root / f'{case}.pt')  # tensors untouched: hash ok
    out['nan_weights'] = _nan_ckpt(root)
    return out


@pytest.mark.parametrize('case', sorted(CONFIG_CASES))
def test_edited_config_is_refused_at_load_and_node_start_up(edited_ckpts, case):
    """Hand edits used to raise raw TypeError / AttributeError (or, binning: null, load):
    now one CheckpointError line naming the file and the field, which the node turns into
    its exit-2 start-up line (STARTUP_ERRORS)."""
    from lsn_ros.nodes.common import one_line, STARTUP_ERRORS
    path = edited_ckpts[case]
    for load in (lambda: load_checkpoint(path),
                 lambda: serving.load_for_sensor(str(path), fingers=2, task='objects')):
        with pytest.raises(CheckpointError) as ei:
            load()
        msg = str(ei.value)
        assert isinstance(ei.value, STARTUP_ERRORS) and one_line(ei.value) == msg
        assert msg.startswith(f'{path}: checkpoint field ') and CONFIG_CASES[case] in msg
        assert msg.endswith('restore the file or retrain')


def test_an_unregistered_model_name_says_to_import_its_module(tmp_path):
    raw = torch.load(MODELS / 'objects.pt', map_location='cpu', weights_only=True)
    raw['model']['name'] = 'my_plugin_net'
    path = _resave_raw(raw, tmp_path / 'plugin.pt')
    with pytest.raises(CheckpointError, match=r"^.*plugin\.pt: checkpoint field 'model\.name': "
                                              r"unknown model 'my_plugin_net'; known: .*"
                                              r'import the module that registers it'):
        load_checkpoint(path)


@pytest.fixture(scope='module')
def tiny_bag(tmp_path_factory) -> Path:
    from lsn_ros.data import synth
    return synth.make('objects', tmp_path_factory.mktemp('bag'), seed=0, per_class=2,
                      n_classes=2, order_pairs=0, n_bins=20, name='grasps')


def test_eval_and_node_refuse_each_damaged_checkpoint_with_one_line(edited_ckpts, tiny_bag,
                                                                    domain_id):
    """Real processes, all started at once: ``lsn-ros eval`` and the classifier node each
    exit 2 with exactly one stderr line naming the file and what is wrong, no traceback."""
    from lsn_ros.nodes.probe import node_command
    env = rosenv.loopback_env(domain_id)
    want = dict(CONFIG_CASES, nan_weights='weights hold NaN/Inf values')
    procs = {}
    for case in SUBPROCESS_CASES:  # the rest: in-process above (same code path)
        path = edited_ckpts[case]
        procs[('eval', case)] = [sys.executable, '-m', 'lsn_ros.cli', 'eval', '--ckpt',
                                 str(path), '--bags', str(tiny_bag)]
    for case in ('kwargs_null', 'nan_weights'):  # every case in-process above
        path = edited_ckpts[case]
        procs[('classifier', case)] = node_command('classifier', '-p', f'checkpoint:={path}')
    running = {k: subprocess.Popen(cmd, env=env, cwd=ROOT, stdout=subprocess.PIPE,
                                   stderr=subprocess.PIPE, text=True)
               for k, cmd in procs.items()}
    for (who, case), p in running.items():
        out, err = p.communicate(timeout=240)
        head = 'lsn-ros eval: error: ' if who == 'eval' else 'classifier: cannot start: '
        lines = [ln for ln in err.splitlines() if ln.strip()]
        assert p.returncode == 2, (who, case, p.returncode, err[-2000:])
        assert len(lines) == 1 and 'Traceback' not in out + err, (who, case, err)
        assert lines[0].startswith(f'{head}{edited_ckpts[case]}: ') and want[case] in lines[0], \
            (who, case, lines[0])


# --------------------------------------------------------------------------- engine
T0 = 1_000_000_000


def _stream(n_bins: int, bin_ns: int, n_taxels: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    n = 6 * n_bins
    t = T0 + np.sort(rng.integers(0, n_bins * bin_ns, n))
    return make_events(t, rng.integers(0, n_taxels, n), rng.integers(0, 2, n))


def _poison(model, value: float):
    with torch.no_grad():
        model.linear.bias[0] = value
    return model


@pytest.mark.parametrize('value', [float('nan'), float('inf')])
def test_classifier_engine_names_no_class_from_non_finite_scores(value):
    cfg = BinningConfig(0.02, threshold=0, n_bins=16, n_taxels=12)
    ev = _stream(16, cfg.bin_ns, 12)
    good = eng.ClassifierEngine(_logreg(), list('abc'), cfg)
    end = T0 + 17 * cfg.bin_ns
    good.start(T0)
    ok = good.push(ev) + good.advance_to(end)
    assert len(ok) == 16 and ok[-1].final and not good.invalid
    bad = eng.ClassifierEngine(_poison(_logreg(), value), list('abc'), cfg)
    bad.start(T0)
    assert bad.push(ev) + bad.advance_to(end) == []
    assert bad.invalid['non_finite_scores'] == 16 and bad.stop() is None


def test_classifier_engine_partial_window_with_non_finite_final_has_no_final():
    cfg = BinningConfig(0.02, threshold=0, n_bins=16, n_taxels=12)
    m = _logreg()
    ce = eng.ClassifierEngine(m, list('abc'), cfg, publish_every=1)
    ce.start(T0)
    assert len(ce.push(_stream(4, cfg.bin_ns, 12))) >= 3   # finite running decisions
    _poison(m, float('nan'))
    ce.advance_to(T0 + 6 * cfg.bin_ns)
    assert ce.stop() is None, 'an earlier finite decision must not stand in as the final'
    assert ce.invalid['non_finite_scores'] >= 1


@pytest.mark.parametrize('decision', ['stream', 'window'])
def test_slip_engine_refuses_non_finite_scores_and_keeps_the_alarm(decision):
    cfg = BinningConfig(0.001, threshold=0, n_bins=20, n_taxels=12)
    ev = _stream(100, cfg.bin_ns, 12, seed=1)
    good = eng.SlipEngine(_logreg(2, T=20), ['stable', 'slip'], cfg, stride=5,
                          decision=decision)
    n_ok = len(good.push(ev))
    assert n_ok >= 10 and not good.invalid
    bad = eng.SlipEngine(_poison(_logreg(2, T=20), float('nan')), ['stable', 'slip'], cfg,
                         stride=5, decision=decision)
    assert bad.push(ev) == [] and not bad.policy.alarm
    assert bad.invalid['non_finite_scores'] == n_ok


# --------------------------------------------------------------------------- temp files
def test_stale_temp_files_of_the_same_checkpoint_are_removed_on_save(tmp_path):
    m = _logreg(2, L=4, T=5)
    kw = dict(model=m, classes=['a', 'b'], binning=BinningConfig(0.02, n_bins=5, n_taxels=4),
              layout=_toy_layout(4))
    old = time.time() - 3600
    stale = tmp_path / '.m.pt.k3x_9abc.tmp'
    keep = {tmp_path / '.m.pt.notes.tmp',          # not our pattern
            tmp_path / '.other.pt.k3x_9abc.tmp',   # another checkpoint's temp
            tmp_path / '.m.pt.state.k3x_9abc.tmp',  # the .state file's, not m.pt's
            tmp_path / 'm.pt.k3x_9abc.tmp'}        # not hidden: not ours
    for f in keep | {stale}:
        f.write_bytes(b'partial')
        os.utime(f, (old, old))
    running = tmp_path / '.m.pt.live0001.tmp'       # a save in progress elsewhere
    running.write_bytes(b'partial')
    save_checkpoint(tmp_path / 'm.pt', **kw)
    assert not stale.exists()
    assert all(f.exists() for f in keep | {running})
    assert load_checkpoint(tmp_path / 'm.pt').classes == ['a', 'b']
    assert sorted(p.name for p in tmp_path.glob('.m.pt.*.tmp')) == sorted(
        p.name for p in keep | {running} if p.name.startswith('.m.pt.'))


_SAVE_CHILD = r'''
import os, sys, time
import torch
from lsn_ros import checkpoint as c
from lsn_ros.data.binning import BinningConfig
from lsn_ros.data.layout import SensorLayout
from lsn_ros.snn import registry
import numpy as np
path, seed, stall = sys.argv[1], int(sys.argv[2]), sys.argv[3]
torch.manual_seed(seed)
m = registry.build_model('logreg', n_locations=4, n_channels=2, n_steps=5, n_classes=2)
lay = SensorLayout(name='toy-4', coords=np.stack([np.arange(4), np.zeros(4)], 1)
                   .astype(float), fingers=1, taxels_per_finger=4)
if stall != '-':
    def fsync(fd):  # the data are written; die before the rename
        open(stall, 'w').close()
        time.sleep(600)
    os.fsync = fsync
c.save_checkpoint(path, model=m, classes=['a', 'b'], binning=BinningConfig(
    0.02, n_bins=5, n_taxels=4), layout=lay)
print('saved')
'''


def test_kill_9_mid_save_keeps_the_old_file_and_the_next_save_cleans_up(tmp_path):
    """A real SIGKILL after the temp file was written, before the rename: the previous
    checkpoint is intact, the temp file stays; the next save (a new process) removes it."""
    dst, marker = tmp_path / 'run.pt', tmp_path / 'stalled'
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    save_checkpoint(dst, model=_logreg(2, seed=0, L=4, T=5), classes=['a', 'b'],
                    binning=BinningConfig(0.02, n_bins=5, n_taxels=4), layout=_toy_layout(4))
    before = read_raw(dst)['state_dict']
    child = subprocess.Popen([sys.executable, '-c', _SAVE_CHILD, str(dst), '1', str(marker)],
                             env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 120
        while not marker.exists():
            assert child.poll() is None and time.monotonic() < deadline, \
                child.stderr.read().decode()
            time.sleep(0.05)
        os.kill(child.pid, signal.SIGKILL)
        assert child.wait(30) == -signal.SIGKILL
    finally:
        if child.poll() is None:
            child.kill()
            child.wait()
        child.stdout.close()
        child.stderr.close()
    temps = list(tmp_path.glob('.run.pt.*.tmp'))
    assert len(temps) == 1 and temps[0].stat().st_size > 1000  # written, never renamed
    after = read_raw(dst)['state_dict']
    assert all(torch.equal(before[k], after[k]) for k in before), 'old file must be intact'
    nxt = subprocess.run([sys.executable, '-c', _SAVE_CHILD, str(dst), '1', '-'], env=env,
                         capture_output=True, text=True, timeout=120)
    assert nxt.returncode == 0, nxt.stderr
    assert not list(tmp_path.glob('.run.pt.*.tmp'))
    assert f'{dst}: removed 1 temp file(s) left by an interrupted save' in nxt.stderr
    new = read_raw(dst)['state_dict']
    assert not all(torch.equal(before[k], new[k]) for k in before)


# --------------------------------------------------------------------------- bag provenance
def test_verify_sources_rules(tmp_path):
    a, b = str(tmp_path / 'a'), str(tmp_path / 'b')
    os.makedirs(a)
    prov = {'sources': [{'path': a, 'sha256': '1' * 64}, {'path': '/gone/b', 'sha256': '2' * 64}]}
    ok = [{'path': a, 'sha256': '1' * 64}, {'path': b, 'sha256': '2' * 64}]
    ckpt_mod.verify_sources(prov, ok, 'm.pt')
    ckpt_mod.verify_sources(prov, ok, 'm.pt', same_set=True)
    # same path, other hash
    with pytest.raises(ckpt_mod.BagChanged, match=rf'^{a}: bag changed since m\.pt was made '
                                                  r'from it \(sha256 111111111111\.\.\. then'):
        ckpt_mod.verify_sources(prov, [{'path': a, 'sha256': '3' * 64}], 'm.pt')
    # moved bag (recorded path gone), same name, other hash
    with pytest.raises(ckpt_mod.BagChanged, match=rf'^{b}: bag changed'):
        ckpt_mod.verify_sources(prov, [{'path': b, 'sha256': '3' * 64}], 'm.pt')
    # another bag of the same name while the recorded one still exists: not the same bag
    other = str(tmp_path / 'elsewhere' / 'a')
    ckpt_mod.verify_sources(prov, [{'path': other, 'sha256': '3' * 64}], 'm.pt')
    # resume / heldout: the same bags, same order
    with pytest.raises(ckpt_mod.BagChanged, match='another order'):
        ckpt_mod.verify_sources(prov, ok[::-1], 'm.pt', same_set=True)
    with pytest.raises(ckpt_mod.BagChanged, match=r'recorded 2 bag\(s\), 1 given'):
        ckpt_mod.verify_sources(prov, ok[:1], 'm.pt', same_set=True)
    with pytest.raises(ckpt_mod.BagChanged, match=rf'^{b}: bag changed'):
        ckpt_mod.verify_sources(prov, [ok[0], {'path': b, 'sha256': '4' * 64}], 'm.pt',
                                same_set=True)
    # a TactileSGNet folder records no bags: nothing to check
    ckpt_mod.verify_sources({'sources': {'tactilesgnet_folder': a}}, ok, 'm.pt')


def _one_err_line(capsys) -> str:
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.strip() and 'BagDataset' not in ln]
    assert len(lines) == 1 and 'Traceback' not in err, err
    return lines[0]


def _regrow(bag: Path, seed: int) -> None:
    """Record the bag again under the same path (other grasps: another sha256)."""
    from lsn_ros.data import synth
    shutil.rmtree(bag)
    synth.make('objects', bag.parent, seed=seed, per_class=2, n_classes=2, order_pairs=0,
               n_bins=20, name=bag.name)


TRAIN = ['--task', 'objects', '--model', 'logreg', '--n-bins', '20', '--seed', '0',
         '--no-progress']


def test_eval_refuses_a_bag_that_changed_since_training(tmp_path, capsys):
    from lsn_ros.cli import main
    from lsn_ros.data import synth
    bag = synth.make('objects', tmp_path / 'bags', seed=0, per_class=2, n_classes=2,
                     order_pairs=0, n_bins=20, name='grasps')
    ck = tmp_path / 'lr.pt'
    assert main(['train', '--bags', str(bag), *TRAIN, '--epochs', '1', '--out', str(ck)]) == 0
    ev = ['eval', '--ckpt', str(ck), '--bags', str(bag), '--no-timesteps']
    assert main(ev) == 0
    capsys.readouterr()
    _regrow(bag, seed=1)
    assert main(ev) == 2
    line = _one_err_line(capsys)
    assert line.startswith(f'lsn-ros eval: error: {bag}: bag changed since {ck} was made '
                           'from it (sha256 ') and line.endswith(
        'restore the bag or retrain (--no-verify-bags skips this check)')
    assert main(ev + ['--no-verify-bags']) == 0  # another bag of that name, knowingly
    assert 'accuracy' in capsys.readouterr().out


def test_resume_refuses_changed_bags_and_goes_on_with_the_original_ones(tmp_path, capsys):
    from lsn_ros.cli import main
    from lsn_ros.data import synth
    bag = synth.make('objects', tmp_path / 'bags', seed=0, per_class=2, n_classes=2,
                     order_pairs=0, n_bins=20, name='grasps')
    keep = tmp_path / 'original'
    shutil.copytree(bag, keep)
    ck = tmp_path / 'run.pt'
    cmd = ['train', '--bags', str(bag), *TRAIN, '--epochs', '3', '--out', str(ck)]
    assert main(cmd + ['--stop-after', '1']) == 0
    state = Path(str(ck) + '.state')
    assert state.is_file() and not ck.exists()
    stale = tmp_path / f'.{state.name}.abcd_123.tmp'  # a save killed long ago
    stale.write_bytes(b'partial')
    os.utime(stale, (time.time() - 600,) * 2)
    capsys.readouterr()
    _regrow(bag, seed=1)
    assert main(cmd + ['--resume']) == 2
    line = _one_err_line(capsys)
    assert line.startswith(f'lsn-ros train: error: {bag}: bag changed since {state} was '
                           'made from it') and line.endswith(
        'resume with the bags the run started on, or train again without --resume')
    assert state.is_file() and not ck.exists(), 'a refused resume changes nothing'
    shutil.rmtree(bag)
    shutil.copytree(keep, bag)
    assert main(cmd + ['--resume']) == 0
    assert ck.is_file() and not state.exists() and not stale.exists()
    assert read_raw(ck)['provenance']['epochs_trained'] == 3


def test_heldout_eval_needs_the_crossval_bags_in_their_order(tmp_path, capsys):
    """--heldout indexes the round's test split into the bags' samples: the same bags in
    another order would silently test on training samples; refused, the right order runs."""
    from lsn_ros.cli import main
    from lsn_ros.data import synth
    bags = [synth.make('objects', tmp_path / 'bags', seed=s, per_class=3, n_classes=2,
                       order_pairs=0, n_bins=20, name=f'part{s}') for s in (0, 1)]
    ck = tmp_path / 'round.pt'
    assert main(['crossval', '--bags', *map(str, bags), '--model', 'logreg', '--n-bins', '20',
                 '--splits', '1', '--epochs', '1', '--device', 'cpu',
                 '--json', str(tmp_path / 'cv.json'), '--save-ckpt', str(ck)]) == 0
    saved = sorted(tmp_path.glob('round*.pt'))
    assert saved, list(tmp_path.iterdir())
    ev = ['eval', '--ckpt', str(saved[0]), '--heldout', '--no-timesteps', '--bags']
    capsys.readouterr()
    assert main(ev + [str(bags[1]), str(bags[0])]) == 2
    line = _one_err_line(capsys)
    assert line == (f'lsn-ros eval: error: {saved[0]}: the same bags in another order: pass '
                    'them in the recorded order (part0 part1) (--no-verify-bags skips this '
                    'check)')
    assert main(ev + [str(bags[0]), str(bags[1])]) == 0
