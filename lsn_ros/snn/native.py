"""Native (C) loops for the sequential neuron recurrences, with the Python loop as fallback.

The fused neuron paths (:class:`~lsn_ros.snn.neurons._LIFSeq`, the SRM spike loop of
:mod:`~lsn_ros.snn.srm`) already apply every linear map to all steps at once; what is
left is an element-wise recurrence of 2-5 torch ops per step, where the per-op dispatch
(~5-15 µs) dominates on small layers. ``_kernels.c`` runs each recurrence as one C loop
over the whole sequence.

It is compiled on first use with the system C compiler (``$CC`` or ``cc``; under a second,
no torch headers) into a per-user cache keyed by the source and compiler
(``$LSN_ROS_CACHE`` or ``~/.cache/lsn_ros/native``; written atomically, so concurrent
processes are safe) and loaded with ctypes, which releases the GIL during a call.
When no compiler is there, or ``LSN_ROS_NATIVE=0``, every caller uses its Python loop
(same results, tested equal; slower) and :func:`status` says why.
"""
from __future__ import annotations

import ctypes
import hashlib
import logging
import os
import shutil
import subprocess
import sys
import tempfile
import threading
from pathlib import Path
from typing import Any

import torch
from torch import Tensor

__all__ = ['lib', 'available', 'status', 'lif_forward', 'lif_backward', 'srm_fire',
           'srm_step', 'srm_fc_scan']

_SRC = Path(__file__).with_name('_kernels.c')
_FLAGS = ['-O3', '-ffp-contract=off', '-fno-fast-math', '-shared', '-fPIC']
_LOG = logging.getLogger(__name__)
_lock = threading.Lock()
_state: dict[str, Any] = {'lib': None, 'held': None, 'tried': False,
                         'why': 'not loaded yet'}
_SUFFIX = {torch.float32: ('f32', ctypes.c_float), torch.float64: ('f64', ctypes.c_double)}


def _cache_dir() -> Path:
    env = os.environ.get('LSN_ROS_CACHE')
    if env:
        return Path(env) / 'native'
    base = os.environ.get('XDG_CACHE_HOME') or os.path.join(os.path.expanduser('~'), '.cache')
    return Path(base) / 'lsn_ros' / 'native'


def _compiler() -> str | None:
    for cand in (os.environ.get('CC'), 'cc', 'gcc', 'clang'):
        if cand and shutil.which(cand):
            return shutil.which(cand)
    return None


def _build(cc: str) -> Path:
    """Compile ``_kernels.c`` into the cache (if not there yet); return the .so path."""
    src = _SRC.read_bytes()
    ver = subprocess.run([cc, '--version'], capture_output=True, text=True,
                         timeout=30).stdout.splitlines()[:1]
    key = hashlib.sha256(src + repr((ver, _FLAGS, sys.platform,
                                     os.uname().machine)).encode()).hexdigest()[:16]
    out_dir = _cache_dir()
    so = out_dir / f'lsn_kernels_{key}.so'
    if so.exists():
        return so
    out_dir.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix='.build_', suffix='.so', dir=out_dir)
    os.close(fd)
    try:
        r = subprocess.run([cc, *_FLAGS, '-o', tmp, str(_SRC), '-lm'], capture_output=True,
                           text=True, timeout=120)
        if r.returncode != 0:
            raise RuntimeError(f'{cc} failed: {r.stderr.strip()[:500]}')
        os.replace(tmp, so)  # atomic: a concurrent process sees no half-written file
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return so


def _declare(so: ctypes.CDLL) -> None:
    p, i64, u8 = ctypes.c_void_p, ctypes.c_int64, ctypes.c_void_p
    for suf, real in (('f32', ctypes.c_float), ('f64', ctypes.c_double)):
        f = getattr(so, f'lsn_lif_fwd_{suf}')
        f.argtypes, f.restype = [p, p, p, p, p, i64, i64, real, real], None
        f = getattr(so, f'lsn_lif_bwd_{suf}')
        f.argtypes, f.restype = [p, p, p, p, p, i64, i64, real, real, real], None
        f = getattr(so, f'lsn_srm_fire_{suf}')
        f.argtypes, f.restype = [p, p, p, p, u8, i64, i64, real, real, real], None
        f = getattr(so, f'lsn_srm_step_{suf}')
        f.argtypes, f.restype = [p, p, p, p, p, p, i64, real, real, real, real, real], None
        f = getattr(so, f'lsn_srm_fc_scan_{suf}')
        f.argtypes, f.restype = [p, p, p, p, p, i64, i64, i64, i64, real, real, real, real,
                                 real], None


def lib() -> ctypes.CDLL | None:
    """The loaded kernel library, or ``None`` (disabled or not buildable; see
    :func:`status`). Built and loaded once per process."""
    if _state['tried']:
        return _state['lib']
    with _lock:
        if _state['tried']:
            return _state['lib']
        try:
            if os.environ.get('LSN_ROS_NATIVE', '1').strip().lower() in ('0', 'false', 'no',
                                                                          'off'):
                raise RuntimeError('disabled by LSN_ROS_NATIVE=0')
            cc = _compiler()
            if cc is None:
                raise RuntimeError('no C compiler (cc / gcc / clang, or $CC) on PATH')
            path = str(_build(cc))
            so = ctypes.CDLL(path)
            _declare(so)
            # the same library through PyDLL: calls that keep the GIL, for per-bin kernels
            # of a few microseconds, where releasing it would hand the interpreter to
            # another thread for up to a switch interval (a live-latency outlier)
            held = ctypes.PyDLL(path)
            _declare(held)
            _state.update(lib=so, held=held, why=f'native kernels from {so._name}')
        except Exception as e:  # noqa: BLE001 - any failure means: use the Python loop
            _state.update(lib=None, held=None, why=f'Python loops ({e})')
            _LOG.info('lsn_ros native kernels unavailable, using Python loops: %s', e)
        _state['tried'] = True
    return _state['lib']


def available() -> bool:
    """True when the native kernels are loaded (building them if needed)."""
    return lib() is not None


def status() -> str:
    """One line: which implementation the recurrences use and why."""
    lib()
    return _state['why']


def usable(*tensors: Tensor) -> bool:
    """True when the kernels can run on these tensors (CPU, float32/float64, one dtype,
    no autograd needed through them) and are available."""
    t0 = tensors[0]
    if t0.device.type != 'cpu' or t0.dtype not in _SUFFIX:
        return False
    if any(t.device.type != 'cpu' or t.dtype != t0.dtype for t in tensors):
        return False
    return lib() is not None


def _ptr(t: Tensor | None) -> int | None:
    if t is None:
        return None
    if not t.is_contiguous():
        raise ValueError('native kernels need contiguous tensors')
    return t.data_ptr()


def lif_forward(i_seq: Tensor, v0: Tensor, z0: Tensor, v_seq: Tensor, z_seq: Tensor,
                decay: float, u_th: float) -> None:
    """Fill potentials ``v_seq`` and spikes ``z_seq`` ``(n, ...)`` from the state
    ``(v0, z0)`` before step 0 (see ``lsn_lif_fwd`` in ``_kernels.c``)."""
    suf, real = _SUFFIX[i_seq.dtype]
    n = i_seq.shape[0]
    getattr(lib(), f'lsn_lif_fwd_{suf}')(
        _ptr(i_seq), _ptr(v0), _ptr(z0), _ptr(v_seq), _ptr(z_seq), n,
        i_seq.numel() // max(n, 1), real(decay), real(u_th))


def lif_backward(v_seq: Tensor, z_seq: Tensor, gz_seq: Tensor, gv_seq: Tensor | None,
                 gi: Tensor, decay: float, u_th: float, a: float) -> None:
    """Fill ``gi`` = dL/di (see ``lsn_lif_bwd`` in ``_kernels.c``)."""
    suf, real = _SUFFIX[v_seq.dtype]
    n = v_seq.shape[0]
    getattr(lib(), f'lsn_lif_bwd_{suf}')(
        _ptr(v_seq), _ptr(z_seq), _ptr(gz_seq), _ptr(gv_seq), _ptr(gi), n,
        v_seq.numel() // max(n, 1), real(decay), real(u_th), real(a))


def srm_fire(psp: Tensor, hr: Tensor, gr: Tensor, u_seq: Tensor, fired: Tensor,
             theta: float, ar: float, cr: float) -> None:
    """Run the SRM spike loop in place (see ``lsn_srm_fire`` in ``_kernels.c``);
    ``fired`` is a bool tensor shaped like ``psp``."""
    suf, real = _SUFFIX[psp.dtype]
    n = psp.shape[0]
    if fired.dtype != torch.bool:
        raise ValueError('fired must be a bool tensor')
    getattr(lib(), f'lsn_srm_fire_{suf}')(
        _ptr(psp), _ptr(hr), _ptr(gr), _ptr(u_seq), _ptr(fired), n,
        psp.numel() // max(n, 1), real(theta), real(ar), real(cr))


def srm_step(i: Tensor, h: Tensor, g: Tensor, hr: Tensor, gr: Tensor, o: Tensor,
             a: float, c: float, ar: float, cr: float, theta: float) -> None:
    """One SRM step in place on the state ``(h, g, hr, gr)``, spikes into ``o`` (all shaped
    like ``i``; see ``lsn_srm_step`` in ``_kernels.c``): the ops of
    :func:`lsn_ros.snn.srm.srm_step` in the same order, without its ~12 torch dispatches.
    Keeps the GIL (a call takes microseconds)."""
    suf, real = _SUFFIX[i.dtype]
    lib()
    getattr(_state['held'], f'lsn_srm_step_{suf}')(
        _ptr(i), _ptr(h), _ptr(g), _ptr(hr), _ptr(gr), _ptr(o), i.numel(), real(a), real(c),
        real(ar), real(cr), real(theta))


def srm_fc_scan(i1: Tensor, order: Tensor, w2: Tensor, scratch: Tensor, counts: Tensor,
                a: float, c: float, ar: float, cr: float, theta: float) -> None:
    """Two SRM layers scanned over the locations of ``i1 (S, N, H)`` (first layer's input
    current) in ``order`` (int64, visiting order), the second through ``w2 (K, H)``; fills
    ``counts (N, K)`` with the output spike counts (see ``lsn_srm_fc_scan`` in
    ``_kernels.c``). ``scratch``: at least ``5 N H + 4 N K`` values. Keeps the GIL."""
    suf, real = _SUFFIX[i1.dtype]
    s_, n, h = i1.shape
    k = w2.shape[0]
    if order.dtype != torch.int64 or order.numel() != s_ or tuple(w2.shape) != (k, h) or \
            tuple(counts.shape) != (n, k) or scratch.numel() < 5 * n * h + 4 * n * k:
        raise ValueError('srm_fc_scan: inconsistent shapes or dtypes')
    lib()
    getattr(_state['held'], f'lsn_srm_fc_scan_{suf}')(
        _ptr(i1), _ptr(order), _ptr(w2), _ptr(scratch), _ptr(counts), s_, n, h, k, real(a),
        real(c), real(ar), real(cr), real(theta))
