"""Native (C) loops for the sequential neuron recurrences, with the Python loop as fallback.

The fused neuron paths (:class:`~lsn_ros.snn.neurons._LIFSeq`, the SRM spike loop of
:mod:`~lsn_ros.snn.srm`) already apply every linear map to all steps at once; what is
left is an element-wise recurrence of 2-5 torch ops per step, where the per-op dispatch
(~5-15 µs) dominates on small layers. ``_kernels.c`` runs each recurrence as one C loop
over the whole sequence (the type-generic bodies are in ``_kernels_body.h``, which it
includes once per type).

It is compiled on first use with the system C compiler (``$CC`` or ``cc``; under a second,
no torch headers; ``-march=native`` unless ``LSN_ROS_NATIVE_ARCH=0``) into a per-user cache
keyed by the sources, compiler and CPU
(``$LSN_ROS_CACHE/native`` or ``~/.cache/lsn_ros/native``; written atomically, so
concurrent processes are safe) and loaded with ctypes, which releases the GIL during a call.
When no compiler is there, or ``LSN_ROS_NATIVE=0``, every caller uses its Python loop
(same results, tested equal; slower) and :func:`status` says why.

Whatever is loaded runs in every training and node process, so the cache is not trusted
blindly:

- the cache directory is created with mode 0700 and is used only while it (and each folder
  above it) is owned by this user (or root) and not writable by group or others (sticky
  folders such as ``/tmp`` excepted); otherwise nothing is loaded from it: the library is
  built into a fresh private temporary folder (removed once loaded) and :func:`status`
  names the reason;
- next to each ``lsn_kernels_<key>.so`` a sidecar ``lsn_kernels_<key>.so.sha256`` (JSON,
  written atomically) records the sha256 of the library as built and of the sources it
  was built from (all of :data:`_SOURCES`, hashed together); the library is loaded only
  when both match (a tampered, truncated or stale library is rebuilt, and :func:`status`
  says so).
"""
from __future__ import annotations

import ctypes
import hashlib
import json
import logging
import os
import shutil
import stat
import subprocess
import sys
import tempfile
import threading
from pathlib import Path
from typing import Any, Callable

import torch
from torch import Tensor

__all__ = ['lib', 'available', 'status', 'lifx_tag', 'lifx_forward', 'lifx_backward',
           'lifx_forward_ckpt', 'lifx_backward_ckpt', 'ckpt_interval',
           'srm_fire', 'srm_step', 'srm_fc_scan', 'srm_fc_window']

_SRC = Path(__file__).with_name('_kernels.c')
#: every file the build reads: the compiled source first, then each header it includes
#: (found through ``-I`` this folder); all of them are hashed into the cache key and the
#: sidecar's ``source_sha256``
_SOURCES = (_SRC, _SRC.with_name('_kernels_body.h'))
_FLAGS = ['-O3', '-ffp-contract=off', '-fno-fast-math', '-shared', '-fPIC']
# tuned for this CPU's vector units (AVX2 / AVX-512 where present, instead of the baseline
# SSE2); still no contraction or reassociation, so results are
# bitwise those of the portable build (tested). LSN_ROS_NATIVE_ARCH=0, or a compiler that
# refuses the flag, gives the portable build. The cache key names the CPU.
_ARCH_FLAGS = ['-march=native']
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


def _sha256(path: Path | str) -> str:
    h = hashlib.sha256()
    with open(path, 'rb') as f:
        for chunk in iter(lambda: f.read(1 << 20), b''):
            h.update(chunk)
    return h.hexdigest()


def _untrusted(path: Path, *, parents: bool = True) -> str | None:
    """Why ``path`` must not be trusted, or ``None``. Trusted: not a symlink, owned by
    this user, no group/other write bits; with ``parents``, each folder above it owned by
    this user or root and not group/other writable unless sticky (``/tmp``)."""
    uid = os.getuid()
    try:
        st = os.lstat(path)
    except OSError as e:
        return f'{path}: {e.strerror}'
    if stat.S_ISLNK(st.st_mode):
        return f'{path} is a symlink'
    if st.st_uid != uid:
        return f'{path} is owned by uid {st.st_uid}, not {uid}'
    if st.st_mode & 0o022:
        return (f'{path} has mode {stat.S_IMODE(st.st_mode):04o} (group/other can write; '
                'chmod 700 it or remove it)')
    if not parents:
        return None
    for up in Path(os.path.abspath(path)).parents:
        ust = os.stat(up)
        if ust.st_uid not in (uid, 0):
            return f'{up} (above the cache) is owned by uid {ust.st_uid}'
        if ust.st_mode & 0o022 and not ust.st_mode & stat.S_ISVTX:
            return (f'{up} (above the cache) has mode {stat.S_IMODE(ust.st_mode):04o} '
                    '(group/other can write)')
    return None


def _private_cache() -> tuple[Path, str | None]:
    """The cache directory (created with mode 0700) and why it is not trusted (or None)."""
    out_dir = _cache_dir()
    try:
        out_dir.parent.mkdir(parents=True, exist_ok=True)
        try:
            out_dir.mkdir(mode=0o700)
        except FileExistsError:
            pass
    except OSError as e:
        return out_dir, f'cannot create {out_dir}: {e.strerror}'
    why = _untrusted(out_dir)
    if why is None and not out_dir.is_dir():
        why = f'{out_dir} is not a directory'
    if why is None and stat.S_IMODE(os.stat(out_dir).st_mode) != 0o700:
        os.chmod(out_dir, 0o700)  # ours and not writable by others: tighten to 0700
    return out_dir, why


def _arch_flags() -> list[str]:
    """The CPU-tuning flags of this build (none with ``LSN_ROS_NATIVE_ARCH=0``)."""
    off = os.environ.get('LSN_ROS_NATIVE_ARCH', '1').strip().lower() in ('0', 'false', 'no',
                                                                         'off')
    return [] if off else list(_ARCH_FLAGS)


def _cpu_identity() -> str:
    """What ``-march=native`` depends on: the CPU model and feature flags (Linux
    /proc/cpuinfo; elsewhere the platform's processor string)."""
    try:
        with open('/proc/cpuinfo', encoding='utf-8', errors='replace') as f:
            lines = f.read().split('\n\n')[0].splitlines()
        keep = [ln for ln in lines if ln.split(':')[0].strip() in (
            'vendor_id', 'cpu family', 'model', 'model name', 'flags', 'Features',
            'CPU implementer', 'CPU part')]
        if keep:
            return '\n'.join(keep)
    except OSError:
        pass
    import platform
    return platform.processor() or platform.machine()


def _source_bytes() -> bytes:
    """Every file of :data:`_SOURCES` in order, each framed as ``name NUL length NUL
    content`` (so no two different source sets give the same bytes)."""
    out = []
    for path in _SOURCES:
        data = path.read_bytes()
        out += [f'{path.name}\0{len(data)}\0'.encode(), data]
    return b''.join(out)


def _identity(cc: str) -> tuple[str, str, list[str]]:
    """(cache key, sha256 of the sources (:func:`_source_bytes`), compiler version
    line)."""
    src = _source_bytes()
    ver = subprocess.run([cc, '--version'], capture_output=True, text=True,
                         timeout=30).stdout.splitlines()[:1]
    arch = _arch_flags()
    key = hashlib.sha256(src + repr((ver, _FLAGS, arch, _cpu_identity() if arch else '',
                                     sys.platform, os.uname().machine)
                                    ).encode()).hexdigest()[:16]
    return key, hashlib.sha256(src).hexdigest(), ver


def _sidecar(so: Path) -> Path:
    return so.with_name(so.name + '.sha256')


def _verify(so: Path, src_sha: str) -> str | None:
    """Why the cached ``so`` must not be loaded, or ``None`` when its sha256 and its
    source's sha256 match the sidecar recorded when it was built."""
    if not so.exists() and not so.is_symlink():
        return 'missing'
    why = _untrusted(so, parents=False)
    if why is not None:
        return why
    side = _sidecar(so)
    try:
        rec = json.loads(side.read_text())
        want_so, want_src = rec['sha256'], rec['source_sha256']
    except (OSError, ValueError, KeyError, TypeError):
        return f'no valid sha256 record ({side.name}) beside it'
    if want_src != src_sha:
        return f'{side.name} records another source (sha256 {str(want_src)[:12]}…)'
    got = _sha256(so)
    if got != want_so:
        return f'its sha256 {got[:12]}… is not the recorded {str(want_so)[:12]}…'
    return None


def _atomic_write(path: Path, data: bytes) -> None:
    fd, tmp = tempfile.mkstemp(prefix='.' + path.name + '.', suffix='.tmp', dir=path.parent)
    try:
        with os.fdopen(fd, 'wb') as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def _compile(cc: str, so: Path, src_sha: str, ver: list[str]) -> None:
    """Compile ``_kernels.c`` (its headers from ``-I`` its folder) into ``so``
    (atomically), its sidecar written first."""
    fd, tmp = tempfile.mkstemp(prefix='.build_', suffix='.so', dir=so.parent)
    os.close(fd)
    try:
        arch = _arch_flags()
        for flags in ([*_FLAGS, *arch], _FLAGS) if arch else (_FLAGS,):
            r = subprocess.run([cc, *flags, '-I', str(_SRC.parent), '-o', tmp, str(_SRC),
                                '-lm'],
                               capture_output=True, text=True, timeout=120)
            if r.returncode == 0:
                break
        if r.returncode != 0:
            raise RuntimeError(f'{cc} failed: {r.stderr.strip()[:500]}')
        os.chmod(tmp, 0o700)
        rec = {'sha256': _sha256(tmp), 'source_sha256': src_sha, 'compiler': ver,
               'flags': flags}
        _atomic_write(_sidecar(so), (json.dumps(rec, indent=1) + '\n').encode())
        os.replace(tmp, so)  # atomic: a concurrent process sees no half-written file
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def _build(cc: str) -> tuple[Path, str, Path | None]:
    """Find or build the verified library: ``(path, note for status, temp dir to remove
    once loaded or None)``."""
    key, src_sha, ver = _identity(cc)
    name = f'lsn_kernels_{key}.so'
    out_dir, why = _private_cache()
    if why is not None:
        _LOG.warning('lsn_ros native cache not trusted (%s): building in a private temp dir',
                     why)
        tmp_dir = Path(tempfile.mkdtemp(prefix='lsn_ros_native_'))   # mode 0700, ours
        so = tmp_dir / name
        try:
            _compile(cc, so, src_sha, ver)
        except BaseException:
            shutil.rmtree(tmp_dir, ignore_errors=True)
            raise
        return so, f'cache {out_dir} not trusted: {why}; built in a private temp dir', tmp_dir
    so = out_dir / name
    bad = _verify(so, src_sha)
    if bad is None:
        return so, '', None
    note = ''
    if bad != 'missing':
        _LOG.warning('lsn_ros native library %s not loaded (%s): rebuilding', so, bad)
        note = f'rebuilt: the cached library was not loaded ({bad})'
    _compile(cc, so, src_sha, ver)
    bad = _verify(so, src_sha)
    if bad is not None:
        raise RuntimeError(f'{so} fails its check right after the build ({bad})')
    return so, note, None


def _declare(so: ctypes.CDLL) -> None:
    p, i64, u8 = ctypes.c_void_p, ctypes.c_int64, ctypes.c_void_p
    for suf, real in (('f32', ctypes.c_float), ('f64', ctypes.c_double)):
        f = getattr(so, f'lsn_srm_fire_{suf}')
        f.argtypes, f.restype = [p, p, p, p, u8, i64, i64, real, real, real], None
        f = getattr(so, f'lsn_srm_step_{suf}')
        f.argtypes, f.restype = [p, p, p, p, p, p, i64, real, real, real, real, real], None
        f = getattr(so, f'lsn_srm_fc_scan_{suf}')
        f.argtypes, f.restype = [p, p, p, p, p, i64, i64, i64, i64, real, real, real, real,
                                 real], None
        f = getattr(so, f'lsn_srm_fc_window_{suf}')
        f.argtypes, f.restype = [p] * 10 + [i64] * 5 + [real] * 5, None
    for tag, real in (('f64', ctypes.c_double), ('f32', ctypes.c_float),
                      ('b16b16', ctypes.c_float), ('b16f32', ctypes.c_float)):
        f = getattr(so, f'lsn_lifx_fwd_{tag}')
        f.argtypes, f.restype = [p, p, p, p, p, p, i64, i64, i64, real, real], None
        f = getattr(so, f'lsn_lifx_bwd_{tag}')
        f.argtypes, f.restype = [p, p, p, p, p, p, p, i64, i64, i64, real, real, real], None
        f = getattr(so, f'lsn_lifx_fwdc_{tag}')
        f.argtypes, f.restype = [p, p, p, p, p, p, p, i64, i64, i64, i64, real, real], None
        f = getattr(so, f'lsn_lifx_bwdc_{tag}')
        f.argtypes, f.restype = [p, p, p, p, p, p, p, p, p, p, i64, i64, i64, i64, i64, real,
                                 real, real], None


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
            built, note, tmp_dir = _build(cc)
            path = str(built)
            try:
                so = ctypes.CDLL(path)
                _declare(so)
                # the same library through PyDLL: calls that keep the GIL, for per-bin
                # kernels of a few microseconds, where releasing it would hand the
                # interpreter to another thread for up to a switch interval (a
                # live-latency outlier)
                held = ctypes.PyDLL(path)
                _declare(held)
            finally:
                if tmp_dir is not None:   # mapped once loaded: the file is not needed
                    shutil.rmtree(tmp_dir, ignore_errors=True)
            _state.update(lib=so, held=held, why=f'native kernels from {path}'
                          + (f' ({note})' if note else ''))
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


#: (input dtype, spike dtype) -> kernel tag of the ordered, mixed-precision LIF kernels
_LIFX = {(torch.float64, torch.float64): ('f64', ctypes.c_double),
         (torch.float32, torch.float32): ('f32', ctypes.c_float),
         (torch.bfloat16, torch.bfloat16): ('b16b16', ctypes.c_float),
         (torch.bfloat16, torch.float32): ('b16f32', ctypes.c_float)}


def lifx_tag(i_dtype: torch.dtype, z_dtype: torch.dtype) -> str | None:
    """The ``lsn_lifx`` kernel for input currents in ``i_dtype`` and spikes in ``z_dtype``
    (the membrane is float64 for float64 input, else float32), or ``None``."""
    hit = _LIFX.get((i_dtype, z_dtype))
    return hit[0] if hit else None


def _order_ptr(order: Tensor | None, n: int) -> int | None:
    if order is None:
        return None
    if order.dtype != torch.int64 or order.numel() != n or order.device.type != 'cpu':
        raise ValueError('order must be a CPU int64 tensor of one index per position')
    return _ptr(order)


#: neurons per position below which a LIF sequence runs on one thread (the split costs a
#: few tens of microseconds)
_MIN_SPLIT = 1 << 14
_pool_lock = threading.Lock()
_pool: dict[str, Any] = {'exec': None, 'size': 0}


def _column_ranges(w: int) -> list[tuple[int, int]]:
    """Disjoint column ranges of a ``w``-neuron sequence for ``torch.get_num_threads()``
    threads (a multiple of 16 values each: no two threads write one cache line)."""
    t = min(torch.get_num_threads(), w // _MIN_SPLIT)
    if t <= 1:
        return [(0, w)]
    step = ((w + t - 1) // t + 15) // 16 * 16
    return [(a, min(a + step, w)) for a in range(0, w, step)]


def _columns(call: Any, w: int) -> None:
    """``call(j0, j1)`` over :func:`_column_ranges` of ``w``, the ranges after the first on
    a thread pool (the kernels release the GIL), the first on this thread."""
    ranges = _column_ranges(w)
    if len(ranges) == 1:
        call(0, w)
        return
    with _pool_lock:
        if _pool['size'] < len(ranges) - 1:
            from concurrent.futures import ThreadPoolExecutor
            if _pool['exec'] is not None:
                _pool['exec'].shutdown(wait=False)
            _pool.update(exec=ThreadPoolExecutor(len(ranges) - 1,
                                                 thread_name_prefix='lsn_lif'),
                         size=len(ranges) - 1)
        ex = _pool['exec']
    futs = [ex.submit(call, a, b) for a, b in ranges[1:]]
    try:
        call(*ranges[0])
    finally:
        for f in futs:
            f.result()


def _bases(*tensors: Tensor | None) -> list[tuple[int, int] | None]:
    """``(address, value size)`` of each contiguous tensor (``None`` stays ``None``),
    checked once before any thread runs a range."""
    return [None if t is None else (_ptr(t), t.element_size()) for t in tensors]


def _at(base: tuple[int, int] | None, j: int) -> int | None:
    """Address of value ``j`` from a :func:`_bases` entry."""
    return None if base is None else base[0] + j * base[1]


def lifx_forward(i_seq: Tensor, v0: Tensor, z0: Tensor, order: Tensor | None, v_seq: Tensor,
                 z_seq: Tensor, decay: float, u_th: float) -> None:
    """LIF over dim 0 of ``i_seq (n, ...)`` visited in ``order`` (``None``: natural),
    every position read and written in place: potentials into ``v_seq`` (membrane dtype,
    every step kept for :func:`lifx_backward`), spikes into ``z_seq`` (see
    ``lsn_lifx_fwd`` in ``_kernels.c``)."""
    tag, real = _LIFX[(i_seq.dtype, z_seq.dtype)]
    n = i_seq.shape[0]
    w = i_seq.numel() // max(n, 1)
    if v_seq.numel() != n * w:
        raise ValueError(f'v_seq has {v_seq.numel()} values, not one per input ({n * w})')
    fn, op = getattr(lib(), f'lsn_lifx_fwd_{tag}'), _order_ptr(order, n)
    bi, b0, bz0, bv, bz = _bases(i_seq, v0, z0, v_seq, z_seq)
    _columns(lambda a, b: fn(_at(bi, a), _at(b0, a), _at(bz0, a), op, _at(bv, a),
                             _at(bz, a), n, b - a, w, real(decay), real(u_th)), w)


def lifx_backward(v_seq: Tensor, gz_seq: Tensor | None, gv_seq: Tensor | None,
                  order: Tensor | None, gi: Tensor, g_first: Tensor, z_dtype: torch.dtype,
                  decay: float, u_th: float, a: float) -> None:
    """BPTT of :func:`lifx_forward`: ``gi`` = dL/di in the input's dtype, ``g_first`` the
    membrane-dtype gradient at the first visited step (see ``lsn_lifx_bwd``)."""
    tag, real = _LIFX[(gi.dtype, z_dtype)]
    n = v_seq.shape[0]
    w = v_seq.numel() // max(n, 1)
    carry = torch.empty(w, dtype=v_seq.dtype)
    fn, op = getattr(lib(), f'lsn_lifx_bwd_{tag}'), _order_ptr(order, n)
    bv, bgz, bgv, bgi, bgf, bc = _bases(v_seq, gz_seq, gv_seq, gi, g_first, carry)
    _columns(lambda j0, j1: fn(_at(bv, j0), _at(bgz, j0), _at(bgv, j0), op, _at(bgi, j0),
                               _at(bgf, j0), _at(bc, j0), n, j1 - j0, w, real(decay),
                               real(u_th), real(a)), w)


#: checkpointed BPTT (:func:`lifx_forward_ckpt`): columns per block and the potentials
#: recomputed per block (steps x columns, 256 KB in float32, in a core's L2 cache)
CKPT_COLUMNS = 4096
_CKPT_VALUES = 1 << 16


def ckpt_interval(n: int) -> int:
    """Visited steps per checkpoint segment of an ``n``-step sequence."""
    return max(1, min(n, _CKPT_VALUES // CKPT_COLUMNS - 1))


def lifx_forward_ckpt(i_seq: Tensor, v0: Tensor, z0: Tensor, order: Tensor | None,
                      v_last: Tensor, ck: Tensor, z_seq: Tensor, m: int, decay: float,
                      u_th: float) -> None:
    """:func:`lifx_forward` for a checkpointed BPTT: spikes into ``z_seq``, the potential
    of every ``m``-th visited step (not the last) into ``ck`` (``(n - 1) // m`` rows),
    the last visited step's into ``v_last`` (see ``lsn_lifx_fwdc``)."""
    tag, real = _LIFX[(i_seq.dtype, z_seq.dtype)]
    n = i_seq.shape[0]
    w = i_seq.numel() // max(n, 1)
    if ck.numel() != (n - 1) // m * w or v_last.numel() != w:
        raise ValueError(f'ck needs {(n - 1) // m} rows and v_last one of {w} values')
    fn, op = getattr(lib(), f'lsn_lifx_fwdc_{tag}'), _order_ptr(order, n)
    bi, b0, bz0, bv, bc, bz = _bases(i_seq, v0, z0, v_last, ck, z_seq)
    _columns(lambda j0, j1: fn(_at(bi, j0), _at(b0, j0), _at(bz0, j0), op, _at(bv, j0),
                               _at(bc, j0), _at(bz, j0), n, j1 - j0, w, m, real(decay),
                               real(u_th)), w)


def lifx_backward_ckpt(i_seq: Tensor, v0: Tensor, z0: Tensor, ck: Tensor,
                       gz_seq: Tensor | None, gv_last: Tensor | None, order: Tensor | None,
                       gi: Tensor, g_first: Tensor, m: int, z_dtype: torch.dtype,
                       decay: float, u_th: float, a: float) -> None:
    """BPTT of :func:`lifx_forward_ckpt` from its currents and checkpoints: the potentials
    of each segment of ``m`` steps are recomputed in a cache-sized scratch, bitwise the
    forward's (see ``lsn_lifx_bwdc``). ``gv_last``: gradient of the returned state's
    potential (``None``: zero); ``gi``, ``g_first`` as in :func:`lifx_backward`."""
    tag, real = _LIFX[(gi.dtype, z_dtype)]
    n = i_seq.shape[0]
    w = i_seq.numel() // max(n, 1)
    fn, op = getattr(lib(), f'lsn_lifx_bwdc_{tag}'), _order_ptr(order, n)
    bi, b0, bz0, bc, bgz, bgv, bgi, bgf = _bases(i_seq, v0, z0, ck, gz_seq, gv_last, gi,
                                                 g_first)

    def part(j0: int, j1: int) -> None:   # each column range with a scratch of its own
        scratch = torch.empty((m + 1) * CKPT_COLUMNS, dtype=g_first.dtype)
        fn(_at(bi, j0), _at(b0, j0), _at(bz0, j0), _at(bc, j0), _at(bgz, j0),
           _at(bgv, j0), op, _at(bgi, j0), _at(bgf, j0), _ptr(scratch), n, j1 - j0, w, m,
           CKPT_COLUMNS, real(decay), real(u_th), real(a))
    _columns(part, w)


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


def srm_stepper(h: Tensor, g: Tensor, hr: Tensor, gr: Tensor, o: Tensor, a: float,
                c: float, ar: float, cr: float, theta: float) -> Callable[[Tensor], Tensor]:
    """:func:`srm_step` bound to one state ``(h, g, hr, gr)`` and spike buffer ``o``
    (contiguous, updated in place; they must outlive the stepper): ``step(i) -> o`` for a
    contiguous ``i`` shaped like them, with the state's addresses and the constants
    converted once instead of per call."""
    suf, real = _SUFFIX[h.dtype]
    lib()
    fn = getattr(_state['held'], f'lsn_srm_step_{suf}')
    ptrs = [_ptr(t) for t in (h, g, hr, gr, o)]
    n = h.numel()
    if any(t.numel() != n or t.dtype != h.dtype for t in (g, hr, gr, o)):
        raise ValueError('srm_stepper: state tensors of different sizes or dtypes')
    tail = (n, real(a), real(c), real(ar), real(cr), real(theta))

    def step(i: Tensor) -> Tensor:
        if i.numel() != n or i.dtype != h.dtype or not i.is_contiguous():
            raise ValueError(f'srm_stepper: expected a contiguous {h.dtype} input of '
                             f'{n} values, got {tuple(i.shape)} {i.dtype}')
        fn(i.data_ptr(), *ptrs, *tail)
        return o
    return step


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


def srm_fc_window(x: Tensor, tw1: Tensor, tw2: Tensor, lw1: Tensor, lw2: Tensor,
                  order: Tensor, scratch: Tensor, c1: Tensor, c2: Tensor, a: float, c: float,
                  ar: float, cr: float, theta: float) -> None:
    """Both branches of Hybrid_SRM_FC on whole windows ``x (N, S, T)`` (``S`` sites, ``T``
    bins; see ``lsn_srm_fc_window`` in ``_kernels.c``): fills ``c1 (N, K)`` with the TSRM
    output spike counts (fc1 weight transposed ``tw1 (S, H)``, fc2 ``tw2 (K, H)``, scanned
    over time) and ``c2 (N, K)`` with the LSRM ones (``lw1 (T, H)``, ``lw2 (K, H)``,
    scanned over the sites in ``order``, int64). All contiguous, one dtype; the weights
    finite (zero inputs are skipped). ``scratch``: at least ``H (S + T + 5) + 6 K`` values.
    Releases the GIL for more than 4 windows (below, a call of tens of microseconds
    keeps it, as the per-bin kernels do).

    Raises:
        ValueError: on inconsistent shapes, dtypes or a non-contiguous tensor.
    """
    suf, real = _SUFFIX[x.dtype]
    n, s_, t_ = x.shape
    h, k = tw1.shape[1], tw2.shape[0]
    shapes = ((tw1, (s_, h)), (tw2, (k, h)), (lw1, (t_, h)), (lw2, (k, h)), (c1, (n, k)),
              (c2, (n, k)))
    if order.dtype != torch.int64 or order.numel() != s_ or \
            scratch.numel() < h * (s_ + t_ + 5) + 6 * k or \
            any(tuple(t.shape) != want or t.dtype != x.dtype for t, want in shapes) or \
            not all(t.is_contiguous() for t in (x, order, scratch) + tuple(t for t, _ in shapes)):
        raise ValueError('srm_fc_window: inconsistent shapes, dtypes or layout')
    fired = torch.empty(h, dtype=torch.int64)
    so = lib() if n > 4 else (lib() and _state['held'])
    getattr(so, f'lsn_srm_fc_window_{suf}')(
        *(_ptr(t) for t in (x, tw1, tw2, lw1, lw2, order, scratch, c1, c2, fired)), n, s_, t_,
        h, k,
        real(a), real(c), real(ar), real(cr), real(theta))
