"""``lsn_ros.snn.native``: the native (C) neuron loops: equal to the Python loops they replace
(values, spikes, gradients, carried state), built into a fresh cache by a fresh process, and the
Python fallback when disabled. The cache is not trusted blindly: a library whose sha256 is not
the one recorded at build time, or a cache folder others can write to (or owned by someone
else), is never loaded from."""
from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path
import shutil
import stat
import subprocess
import sys

import pytest
import torch

from lsn_ros.snn import native
from lsn_ros.snn.neurons import LIFParameters, LIFState, lif_seq
from lsn_ros.snn.srm import SRMParameters, SRMState, srm_seq

pytestmark = pytest.mark.skipif(not native.available(),
                                reason=f'native kernels unavailable: {native.status()}')


@pytest.fixture
def python_loops(monkeypatch):
    """Make every caller take its Python loop (as without a compiler)."""
    def off():
        monkeypatch.setattr(native, 'usable', lambda *t: False)
    return off


def _lif_run(x, p, state, w):
    x = x.clone().requires_grad_(True)
    st = None if state is None else LIFState(*(t.clone().requires_grad_(True) for t in state))
    z, last = lif_seq(x, p, st, dim=1, order=[2, 0, 3, 1, 4] if x.shape[1] == 5 else None)
    ((z * w).sum() + (last.v * 0.7).sum()).backward()
    grads = [x.grad] + ([] if st is None else [st.v.grad, st.z.grad])
    return z.detach(), last.v.detach(), grads


@pytest.mark.parametrize('dtype', [torch.float32, torch.float64])
@pytest.mark.parametrize('with_state', [False, True])
def test_lif_native_equals_python_loop(dtype, with_state, python_loops):
    torch.manual_seed(0)
    p = LIFParameters(u_th=0.5, decay=0.3, a=0.4)
    x = (torch.rand(6, 5, 7, dtype=dtype) * 0.9)       # scan over dim 1 in an order
    w = torch.randn(6, 5, 7, dtype=dtype)
    state = None
    if with_state:
        state = (torch.rand(6, 7, dtype=dtype), (torch.rand(6, 7) < 0.5).to(dtype))
    z_n, v_n, g_n = _lif_run(x, p, state, w)
    python_loops()
    z_p, v_p, g_p = _lif_run(x, p, state, w)
    assert torch.equal(z_n, z_p)
    assert z_n.sum() > 0 and (1 - z_n).sum() > 0    # both spikes and silences
    torch.testing.assert_close(v_n, v_p, rtol=0, atol=1e-6 if dtype == torch.float32 else 1e-12)
    for a, b in zip(g_n, g_p):
        assert a.abs().sum() > 0
        torch.testing.assert_close(a, b, rtol=0,
                                   atol=1e-5 if dtype == torch.float32 else 1e-12)


@pytest.mark.parametrize('dtype', [torch.float32, torch.float64])
def test_srm_native_equals_python_loop(dtype, python_loops):
    torch.manual_seed(1)
    p = SRMParameters()
    i = torch.randn(40, 3, 6, dtype=dtype) * 8 + 4
    h0 = torch.rand(3, 6, dtype=dtype)
    state = SRMState(h0, h0 * 2, h0 * 0.5, h0 * 0.1)

    def run():
        x = i.clone().requires_grad_(True)
        o, last = srm_seq(x, p, state)
        (o * torch.linspace(-1, 1, 6, dtype=dtype)).sum().backward()
        return o.detach(), last, x.grad

    o_n, s_n, g_n = run()
    python_loops()
    o_p, s_p, g_p = run()
    assert torch.equal(o_n, o_p) and 0 < o_n.mean() < 1
    tol = 1e-4 if dtype == torch.float32 else 1e-10
    for a, b in zip(s_n, s_p):
        torch.testing.assert_close(a, b, rtol=0, atol=tol)
    torch.testing.assert_close(g_n, g_p, rtol=0, atol=tol)


def _child(env_extra: dict[str, str]) -> str:
    code = ('import torch; from lsn_ros.snn import native; from lsn_ros.snn.neurons import '
            'lif_seq; z, _ = lif_seq(torch.full((3, 2), 0.6)); '
            'print(native.available(), int(z.sum())); print(native.status())')
    env = {**os.environ, **env_extra}
    r = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                       env=env, timeout=120)
    assert r.returncode == 0, r.stderr
    return r.stdout


def _sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _sources_sha() -> str:
    """sha256 of every kernel source, each framed as ``name NUL length NUL content``."""
    h = hashlib.sha256()
    for path in native._SOURCES:
        data = path.read_bytes()
        h.update(b'%s\0%d\0' % (path.name.encode(), len(data)))
        h.update(data)
    return h.hexdigest()


def test_fresh_cache_builds_and_loads(tmp_path):
    out = _child({'LSN_ROS_CACHE': str(tmp_path)})
    assert out.startswith('True 6'), out
    cache = tmp_path / 'native'
    built = list(cache.glob('lsn_kernels_*.so'))
    assert len(built) == 1 and str(built[0]) in out
    assert stat.S_IMODE(cache.stat().st_mode) == 0o700
    rec = json.loads((cache / (built[0].name + '.sha256')).read_text())
    assert rec['sha256'] == _sha(built[0])
    assert rec['source_sha256'] == _sources_sha()     # the .c and every header it includes
    assert not [f for f in cache.iterdir() if f.name.startswith('.')]   # no temp file left


def test_kernel_sources_are_functions_not_macros():
    """The kernels are C functions (their type-generic bodies in a header included once per
    type), not multi-line macros: at most a tenth of the kernel source lines end in a
    backslash (continue a macro)."""
    lines = [ln for path in native._SOURCES for ln in path.read_text().splitlines()]
    cont = sum(ln.rstrip().endswith('\\') for ln in lines)
    assert cont * 10 <= len(lines), f'{cont} of {len(lines)} kernel source lines end in \\'


def test_every_kernel_header_is_hashed_and_shipped():
    """Each header the kernel sources include (``#include "..."``) is one of
    native._SOURCES, so it is in the cache key and the sidecar's source_sha256, and
    setup.py ships every one of them as package data (pip and colcon installs)."""
    import ast
    import re
    assert native._SOURCES[0] == native._SRC
    included = {name for path in native._SOURCES for name in re.findall(
        r'^\s*#\s*include\s*"([^"]+)"', path.read_text(), re.M)}
    assert included == {path.name for path in native._SOURCES[1:]}
    tree = ast.parse((Path(__file__).resolve().parents[1] / 'setup.py').read_text())
    (shipped,) = [ast.literal_eval(kw.value) for node in ast.walk(tree)
                  if isinstance(node, ast.Call) for kw in node.keywords
                  if kw.arg == 'package_data']
    assert set(shipped['lsn_ros.snn']) == {path.name for path in native._SOURCES}


def test_an_edited_header_changes_the_key_and_fails_the_record(tmp_path, monkeypatch):
    """Editing only the included header gives another cache key and source sha256, so a
    library recorded for the old header is not loaded ('records another source')."""
    copies = []
    for path in native._SOURCES:
        copies.append(tmp_path / path.name)
        shutil.copyfile(path, copies[-1])
    monkeypatch.setattr(native, '_SOURCES', tuple(copies))
    monkeypatch.setattr(native, '_SRC', copies[0])
    cc = native._compiler()
    key, src_sha, _ = native._identity(cc)
    so = tmp_path / 'lsn_kernels_old.so'
    so.write_bytes(b'\x7fELF built from the old header')
    so.chmod(0o700)
    (tmp_path / (so.name + '.sha256')).write_text(json.dumps(
        {'sha256': _sha(so), 'source_sha256': src_sha}))
    assert native._verify(so, src_sha) is None
    copies[1].write_text(copies[1].read_text() + '/* edited */\n')
    key2, src_sha2, _ = native._identity(cc)
    assert key2 != key and src_sha2 != src_sha
    assert 'records another source' in native._verify(so, src_sha2)


def test_verified_library_is_reused_as_it_is(tmp_path, monkeypatch):
    monkeypatch.setenv('LSN_ROS_CACHE', str(tmp_path))
    so, note, _ = native._build(native._compiler())
    mtime = so.stat().st_mtime_ns
    again, note, tmp_dir = native._build(native._compiler())
    assert (again, note, tmp_dir) == (so, '', None) and so.stat().st_mtime_ns == mtime


def _planted_library(tmp_path: Path, marker: Path) -> Path:
    """A loadable shared library that writes ``marker`` the moment it is loaded (what an
    attacker would plant in the cache)."""
    src = tmp_path / 'evil.c'
    src.write_text('#include <stdio.h>\n__attribute__((constructor)) static void run(void)'
                   ' { FILE *f = fopen(MARKER, "w"); if (f) { fputs("ran", f); fclose(f); } }'
                   '\n')
    so = tmp_path / 'evil.so'
    subprocess.run([native._compiler(), '-shared', '-fPIC', f'-DMARKER="{marker}"', '-o',
                    str(so), str(src)], check=True, timeout=120)
    # the check the test relies on: loading it really runs it
    subprocess.run([sys.executable, '-c', f'import ctypes; ctypes.CDLL({str(so)!r})'],
                   check=True, timeout=60)
    assert marker.read_text() == 'ran'
    marker.unlink()
    return so


def test_tampered_library_is_not_loaded_and_is_rebuilt(tmp_path, monkeypatch):
    monkeypatch.setenv('LSN_ROS_CACHE', str(tmp_path))
    cached, _, _ = native._build(native._compiler())      # the cache as a build leaves it
    recorded = json.loads(cached.with_name(cached.name + '.sha256').read_text())['sha256']
    marker = tmp_path / 'ran'
    shutil.copyfile(_planted_library(tmp_path, marker), cached)    # same name, new bytes
    out = _child({'LSN_ROS_CACHE': str(tmp_path)})
    assert not marker.exists(), 'the tampered library was loaded'
    assert out.startswith('True 6'), out
    assert 'rebuilt' in out and 'is not the recorded' in out, out
    assert _sha(cached) == recorded                 # the rebuilt library is the original


@pytest.mark.parametrize('record', ['missing', 'garbage', 'other source'])
def test_library_without_a_valid_record_is_rebuilt(tmp_path, monkeypatch, record):
    """In-process (_build finds or builds, loads nothing): a library whose sidecar is
    missing, unreadable or names another source is rebuilt, and the new one verifies."""
    monkeypatch.setenv('LSN_ROS_CACHE', str(tmp_path))
    cc = native._compiler()
    so, note, tmp_dir = native._build(cc)
    assert note == '' and tmp_dir is None and so.parent == tmp_path / 'native'
    side = so.with_name(so.name + '.sha256')
    good = side.read_text()
    so.write_bytes(b'\x7fELF not the kernels')
    if record == 'missing':
        side.unlink()
    elif record == 'garbage':
        side.write_text('{"sha256": ')
    else:
        side.write_text(json.dumps({**json.loads(good), 'sha256': _sha(so),
                                    'source_sha256': '0' * 64}))
    again, note, _ = native._build(cc)
    assert again == so and note.startswith('rebuilt'), note
    assert ('records another source' in note) == (record == 'other source'), note
    assert side.read_text() == good and native._verify(so, json.loads(good)[
        'source_sha256']) is None


def _plant_with_matching_record(tmp_path: Path, cache: Path, marker: Path) -> Path:
    """The planted library at the name the loader looks for, with a sidecar that matches
    it: only the folder's ownership and mode can keep it out."""
    key, src_sha, _ = native._identity(native._compiler())
    so = cache / f'lsn_kernels_{key}.so'
    shutil.copyfile(_planted_library(tmp_path, marker), so)
    (cache / (so.name + '.sha256')).write_text(json.dumps(
        {'sha256': _sha(so), 'source_sha256': src_sha}))
    return so


def test_world_writable_cache_is_not_trusted(tmp_path):
    cache = tmp_path / 'native'
    cache.mkdir()
    marker = tmp_path / 'ran'
    _plant_with_matching_record(tmp_path, cache, marker)
    cache.chmod(0o777)
    out = _child({'LSN_ROS_CACHE': str(tmp_path)})
    assert not marker.exists(), 'a library from a world-writable cache was loaded'
    assert out.startswith('True 6'), out                 # built privately instead
    assert 'not trusted' in out and 'mode 0777' in out and 'private temp dir' in out, out
    loaded = Path(out.split('native kernels from ')[1].split(' ')[0])
    assert not loaded.is_relative_to(cache) and not loaded.parent.exists()  # removed
    assert stat.S_IMODE(cache.stat().st_mode) == 0o777     # not "fixed" behind the user


def test_cache_under_a_group_writable_folder_is_not_trusted(tmp_path, monkeypatch):
    top = tmp_path / 'shared_cache'
    top.mkdir()
    (top / 'native').mkdir(mode=0o700)
    top.chmod(0o775)
    monkeypatch.setenv('LSN_ROS_CACHE', str(top))
    _, why = native._private_cache()
    assert why is not None and 'above the cache' in why and '0775' in why
    top.chmod(0o1777)                                      # sticky, like /tmp: fine
    assert native._private_cache()[1] is None


@pytest.mark.skipif(os.getuid() != 0, reason='giving a folder to another uid needs root')
def test_cache_owned_by_another_user_is_not_trusted(tmp_path, monkeypatch):
    cache = tmp_path / 'native'
    cache.mkdir(mode=0o700)
    os.chown(cache, 12345, -1)
    monkeypatch.setenv('LSN_ROS_CACHE', str(tmp_path))
    _, why = native._private_cache()
    assert why is not None and 'owned by uid 12345' in why
    marker = tmp_path / 'ran'
    os.chown(cache, 0, -1)
    _plant_with_matching_record(tmp_path, cache, marker)
    os.chown(cache, 12345, -1)
    out = _child({'LSN_ROS_CACHE': str(tmp_path)})
    assert not marker.exists() and out.startswith('True 6'), out
    assert 'owned by uid 12345' in out, out


def test_existing_private_cache_is_tightened_to_0700(tmp_path, monkeypatch):
    (tmp_path / 'native').mkdir(mode=0o755)
    monkeypatch.setenv('LSN_ROS_CACHE', str(tmp_path))
    cache, why = native._private_cache()
    assert why is None and stat.S_IMODE(cache.stat().st_mode) == 0o700


def test_disabled_falls_back_to_python_loops(tmp_path):
    out = _child({'LSN_ROS_NATIVE': '0', 'LSN_ROS_CACHE': str(tmp_path)})
    assert out.startswith('False 6') and 'LSN_ROS_NATIVE=0' in out, out
    assert not (tmp_path / 'native').exists()


def test_no_compiler_falls_back(tmp_path):
    out = _child({'CC': '', 'PATH': str(tmp_path), 'LSN_ROS_CACHE': str(tmp_path)})
    assert out.startswith('False 6') and 'no C compiler' in out, out


@pytest.mark.parametrize('dtype', [torch.float32, torch.float64])
def test_srm_step_native_is_bitwise_the_torch_step(dtype):
    """The per-bin kernel of the SRM streamers does srm_step's ops in srm_step's order."""
    from lsn_ros.snn.srm import _consts, srm_step
    torch.manual_seed(2)
    p = SRMParameters()
    i_seq = torch.randn(30, 4, 16, dtype=dtype) * 6 + 3
    st_t = None
    st_n = SRMState(*(torch.zeros(4, 16, dtype=dtype) for _ in range(4)))
    fired = 0
    for i in i_seq:
        o_t, st_t = srm_step(i, st_t, p)
        o_n = torch.empty_like(i)
        native.srm_step(i, *st_n, o_n, *_consts(p), float(p.theta))
        assert torch.equal(o_n, o_t)
        for a, b in zip(st_n, st_t):
            assert torch.equal(a, b)
        fired += int(o_t.sum())
    assert 0 < fired < i_seq.numel()   # spikes, silences and refractory periods exercised


@pytest.mark.parametrize('n', [2, 3])
def test_srm_fc_scan_native_equals_the_fused_location_scan(n):
    """The LSRM tail (two SRM layers over the locations in an order, FC between them)
    gives the spike counts of SpikingFC.from_current (float64)."""
    from lsn_ros.snn.srm import _consts
    from lsn_ros.snn.srm_fc import SpikingFC
    torch.manual_seed(3)
    p = SRMParameters()
    net = SpikingFC(20, 16, 3, p, weight_scale=30.0).double()
    i1 = torch.randn(40, n, 16, dtype=torch.float64) * 8 + 2    # (S, N, H)
    order = torch.randperm(40)
    with torch.no_grad():
        _, o2 = net.from_current(i1, order)
    want = o2.sum(0)
    got = torch.full((n, 3), -1.0, dtype=torch.float64)
    scratch = torch.full((5 * n * 16 + 4 * n * 3,), 7.0, dtype=torch.float64)  # zeroed by C
    native.srm_fc_scan(i1, order, net.fc2.weight.detach(), scratch, got, *_consts(p),
                       float(p.theta))
    assert torch.equal(got, want)
    assert 0 < want.sum() < 40 * n * 3
    # a different visiting order changes the result (the order reaches the kernel)
    native.srm_fc_scan(i1, torch.arange(40), net.fc2.weight.detach(), scratch, got,
                       *_consts(p), float(p.theta))
    with torch.no_grad():
        want_nat = net.from_current(i1, torch.arange(40))[1].sum(0)
    assert torch.equal(got, want_nat) and not torch.equal(want_nat, want)
    with pytest.raises(ValueError, match='inconsistent'):
        native.srm_fc_scan(i1, order.int(), net.fc2.weight.detach(), scratch, got,
                           *_consts(p), float(p.theta))


def test_cache_path_that_is_a_file_or_symlink_is_not_trusted(tmp_path, monkeypatch):
    monkeypatch.setenv('LSN_ROS_CACHE', str(tmp_path))
    (tmp_path / 'native').write_text('')
    assert 'not a directory' in native._private_cache()[1]
    (tmp_path / 'native').unlink()
    (tmp_path / 'elsewhere').mkdir(mode=0o700)
    (tmp_path / 'native').symlink_to(tmp_path / 'elsewhere')
    assert 'is a symlink' in native._private_cache()[1]


@pytest.fixture
def casts_around(monkeypatch):
    """Make lif_seq take its previous native path: the float32 kernel with the bf16
    casts and the permuted copies of the order around it (bitwise the same operations)."""
    def old():
        monkeypatch.setattr(native, 'lifx_tag', lambda *a: None)
    return old


@pytest.mark.parametrize('spikes', [None, torch.bfloat16])
@pytest.mark.parametrize('with_state', [False, True])
def test_lif_bf16_currents_equal_the_casts_around_the_float32_kernel(spikes, with_state,
                                                                     casts_around):
    """Under bf16 autocast the currents arrive in bf16: the kernel reads them as they are,
    visits the order in place and writes the gradient in bf16. That must be bitwise what
    casting to float32, permuting, running the float32 kernel, permuting back and casting
    gives (values, spikes, last state, every gradient)."""
    torch.manual_seed(3)
    p = LIFParameters(u_th=0.5, decay=0.3, a=0.4)
    x = (torch.rand(6, 5, 7) * 0.9).bfloat16()
    w = torch.randn(6, 5, 7)
    state = None
    if with_state:
        state = (torch.rand(6, 7), (torch.rand(6, 7) < 0.5).float())

    def run():
        xx = x.clone().requires_grad_(True)
        st = None if state is None else LIFState(*(t.clone().requires_grad_(True)
                                                   for t in state))
        z, last = lif_seq(xx, p, st, dim=1, order=[2, 0, 3, 1, 4], spikes_dtype=spikes)
        ((z.float() * w).sum() + (last.v * 0.7).sum()).backward()
        return z.detach(), last, [xx.grad] + ([] if st is None else [st.v.grad, st.z.grad])
    z_n, last_n, g_n = run()
    casts_around()
    z_p, last_p, g_p = run()
    assert z_n.dtype == z_p.dtype == (spikes or torch.float32)
    assert torch.equal(z_n, z_p) and 0 < z_n.float().mean() < 1
    assert torch.equal(last_n.v, last_p.v) and torch.equal(last_n.z, last_p.z)
    assert g_n[0].dtype == torch.bfloat16
    for a, b in zip(g_n, g_p):
        assert a.abs().sum() > 0 and torch.equal(a, b)


def test_hybrid_lif_gnn_bf16_training_step_is_bitwise_the_cast_path(casts_around):
    """A whole bf16 autocast training step of Hybrid_LIF_GNN (both branches, the LLIF
    order, the hidden spikes in bf16): scores, spikes and every gradient bitwise those of
    the path with the casts and permuted copies."""
    from lsn_ros.data.layout import neutouch
    from lsn_ros.snn.registry import build_model
    lay = neutouch()
    torch.manual_seed(0)
    m = build_model('hybrid_lif_gnn', n_locations=39, n_channels=2, n_steps=20,
                    n_classes=5, coords=lay.coords.tolist(), taxels_per_finger=39)
    x = (torch.rand(3, 39, 2, 20) < 0.3).float()
    y = torch.tensor([0, 3, 4])

    def grads():
        m.zero_grad(set_to_none=True)
        with torch.autocast('cpu', dtype=torch.bfloat16):
            out = m(x)
            loss = m.loss(out, y).float()
        loss.backward()
        return out, {k: p.grad.clone() for k, p in m.named_parameters()}
    out_n, g_n = grads()
    assert out_n.spikes['spatial.fc1'].dtype == torch.bfloat16     # no cast pass
    assert out_n.scores.dtype == torch.float32
    casts_around()
    out_p, g_p = grads()
    assert torch.equal(out_n.scores, out_p.scores)
    assert all(torch.equal(out_n.spikes[k].float(), out_p.spikes[k].float())
               for k in out_n.spikes)
    for k in g_n:
        assert torch.equal(g_n[k], g_p[k]), k
    assert sum(g.abs().sum() for g in g_n.values()) > 0


@pytest.mark.parametrize('bf16', [False, True])
@pytest.mark.parametrize('with_state', [False, True])
def test_lif_inference_keeps_no_history_and_equals_the_training_path(bf16, with_state,
                                                                     monkeypatch):
    """Without autograd, lif_seq keeps one row of potentials and no checkpoint: the
    spikes and the last state must be bitwise those of the training path (which keeps
    checkpoints for the BPTT), in the LLIF order and from a state."""
    torch.manual_seed(4)
    p = LIFParameters(u_th=0.5, decay=0.3, a=0.4)
    x = torch.rand(6, 5, 7) * 0.9
    x = x.bfloat16() if bf16 else x
    state = None
    if with_state:
        state = LIFState(torch.rand(6, 7), (torch.rand(6, 7) < 0.5).float())
    order = [2, 0, 3, 1, 4]
    before = None if state is None else [t.clone() for t in state]
    kept = []
    real = native.lifx_forward_ckpt

    def spy(i_seq, v0, z0, order, v_last, ck, *a):
        kept.append(ck.numel())
        return real(i_seq, v0, z0, order, v_last, ck, *a)
    monkeypatch.setattr(native, 'lifx_forward_ckpt', spy)
    with torch.no_grad():
        z_i, last_i = lif_seq(x, p, state, dim=1, order=order)
    monkeypatch.setattr(native, '_CKPT_VALUES', 4 * native.CKPT_COLUMNS)     # m = 3
    z_t, last_t = lif_seq(x.clone().requires_grad_(True), p, state, dim=1, order=order)
    assert kept == [0, 6 * 7]        # inference: no checkpoint; training: step 3 of 5
    assert z_t.requires_grad and not z_i.requires_grad
    assert torch.equal(z_i, z_t.detach()) and 0 < z_i.float().mean() < 1
    assert torch.equal(last_i.v, last_t.v.detach()) and torch.equal(last_i.z, last_t.z.detach())
    if state is not None:   # the caller's state is read, never written
        assert all(torch.equal(a, b) for a, b in zip(before, state))


_ARCH_CHILD = '''
import json, sys, torch
from lsn_ros.snn import native
from lsn_ros.snn.neurons import LIFParameters, lif_seq
torch.manual_seed(0)
p = LIFParameters(u_th=0.5, decay=0.3, a=0.4)
out = {}
for name, x in (('f32', torch.rand(9, 4, 300) * 0.9),
                ('bf16', (torch.rand(9, 4, 300) * 0.9).bfloat16())):
    x = x.requires_grad_(True)
    z, last = lif_seq(x, p, dim=0, order=[3, 1, 4, 0, 8, 5, 2, 7, 6],
                      spikes_dtype=torch.bfloat16 if name == 'bf16' else None)
    (z.float() * torch.linspace(-1, 1, 300)).sum().backward()
    out[name] = [t.detach().float().flatten().tolist() for t in (z, last.v, x.grad)]
from lsn_ros.snn.registry import build_model
m = build_model('hybrid_srm_fc', n_locations=78, n_channels=2, n_steps=40, n_classes=2,
                hidden=64, weight_scale=20).eval()
xw = (torch.rand(8, 78, 2, 40) < 0.08).float()
out['srm_window'] = m.window_scorer()(xw).flatten().tolist()
json.dump({'status': native.status(), 'out': out}, open(sys.argv[1], 'w'))
'''


def test_cpu_tuned_build_is_bitwise_the_portable_build(tmp_path):
    """The library is built with -march=native (vector units of this CPU) unless
    LSN_ROS_NATIVE_ARCH=0; without contraction or reassociation both builds must give
    bitwise the same spikes, potentials and gradients (float32 and the bf16 kernels) and
    the same SRM FC window scores."""
    res = {}
    for arch in ('1', '0'):
        cache, out = tmp_path / f'cache{arch}', tmp_path / f'out{arch}.json'
        r = subprocess.run([sys.executable, '-c', _ARCH_CHILD, str(out)], text=True,
                           capture_output=True, timeout=300,
                           env={**os.environ, 'LSN_ROS_CACHE': str(cache),
                                'LSN_ROS_NATIVE_ARCH': arch})
        assert r.returncode == 0, r.stderr
        res[arch] = json.loads(out.read_text())
        assert str(cache) in res[arch]['status'], res[arch]['status']
        (side,) = (cache / 'native').glob('*.sha256')
        res[arch]['flags'] = json.loads(side.read_text())['flags']
    assert '-march=native' not in res['0']['flags']
    # the tuned flags are what was asked for, unless this compiler refused them
    assert set(native._FLAGS) <= set(res['1']['flags'])
    assert res['1']['out'] == res['0']['out']
    z = res['0']['out']['bf16'][0]
    assert 0 < sum(z) < len(z)
    assert sum(res['0']['out']['srm_window']) > 0


@pytest.mark.parametrize('dtype', [torch.float32, torch.bfloat16])
def test_lif_sequence_split_over_threads_is_bitwise_one_thread(dtype, monkeypatch):
    """With torch threads > 1 a long LIF sequence's neurons are split into column ranges
    run on a thread pool (the kernels release the GIL): spikes, potentials and every
    gradient bitwise those of one thread, with the LLIF order and a state (and with
    checkpoints every 2 steps and 32-column blocks inside each range)."""
    torch.manual_seed(6)
    monkeypatch.setattr(native, '_MIN_SPLIT', 64)    # split a small layer too
    monkeypatch.setattr(native, 'CKPT_COLUMNS', 32)
    monkeypatch.setattr(native, '_CKPT_VALUES', 3 * 32)  # m = 2
    p = LIFParameters(u_th=0.5, decay=0.3, a=0.4)
    x = (torch.rand(5, 3, 201) * 0.9).to(dtype)
    st = LIFState(torch.rand(3, 201), (torch.rand(3, 201) < 0.5).float())
    w = torch.linspace(-1, 1, 201)

    def run(threads):
        monkeypatch.setattr(torch, 'get_num_threads', lambda: threads)
        xx = x.clone().requires_grad_(True)
        s0 = LIFState(*(t.clone().requires_grad_(True) for t in st))
        z, last = lif_seq(xx, p, s0, dim=0, order=[2, 0, 3, 1, 4])
        ((z.float() * w).sum() + last.v.sum()).backward()
        with torch.no_grad():
            zi, li = lif_seq(x, p, st, dim=0, order=[2, 0, 3, 1, 4])
        return [z.detach(), last.v.detach(), xx.grad, s0.v.grad, s0.z.grad, zi, li.v]
    one = run(1)
    three = run(3)
    assert native._column_ranges(3 * 201) == [(0, 208), (208, 416), (416, 603)]
    assert all(torch.equal(a, b) for a, b in zip(one, three))
    assert 0 < one[0].float().mean() < 1 and one[2].abs().sum() > 0


@pytest.mark.parametrize('dtype', [torch.float32, torch.bfloat16])
@pytest.mark.parametrize('values', [1 << 16, 4 * 32])      # m = 11 (one segment), m = 3
def test_checkpointed_bptt_is_bitwise_the_stored_potential_bptt(dtype, values, casts_around,
                                                                monkeypatch):
    """Training keeps the potentials of every m-th visited step only and recomputes each
    segment per column block in the backward: spikes, the last state and every gradient
    (the state's included) must be bitwise those of the path that keeps all potentials,
    across segment and column-block boundaries, in the LLIF order and from a state."""
    monkeypatch.setattr(native, 'CKPT_COLUMNS', 32)     # 100 columns: blocks 32, 32, 32, 4
    monkeypatch.setattr(native, '_CKPT_VALUES', values)
    torch.manual_seed(8)
    p = LIFParameters(u_th=0.5, decay=0.3, a=0.4)
    n = 11
    x = (torch.rand(4, n, 25) * 0.9).to(dtype)           # scan over dim 1: w = 4 * 25
    st = LIFState(torch.rand(4, 25), (torch.rand(4, 25) < 0.5).float())
    order = torch.randperm(n).tolist()
    w = torch.randn(4, n, 25)

    def run():
        xx = x.clone().requires_grad_(True)
        s = LIFState(*(t.clone().requires_grad_(True) for t in st))
        z, last = lif_seq(xx, p, s, dim=1, order=order,
                          spikes_dtype=torch.bfloat16 if dtype == torch.bfloat16 else None)
        ((z.float() * w).sum() + (last.v * 0.7).sum()).backward()
        return z.detach(), last.v.detach(), [xx.grad, s.v.grad, s.z.grad]
    assert native.ckpt_interval(n) == (3 if values == 128 else n)
    z_c, v_c, g_c = run()
    casts_around()
    z_s, v_s, g_s = run()
    assert torch.equal(z_c, z_s) and 0 < z_c.float().mean() < 1
    assert torch.equal(v_c, v_s)
    for a, b in zip(g_c, g_s):
        assert a.abs().sum() > 0 and torch.equal(a, b)
