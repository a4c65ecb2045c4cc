"""``lsn-ros data``: public datasets fetched into a cache, checked by sha256, and found.

One dataset so far: ``ev-objects``, the TactileSGNet release of NeuTouch **Objects-v0**
(``Ev-Objects.zip``: 720 grasps, 36 objects, 39 taxels × 2 polarities × 250 bins of 20 ms;
Gu, Sng, Taunyazov, Soh, IROS 2020). ``lsn-ros data fetch ev-objects`` downloads it into
the data cache (``$LSN_ROS_DATA``, else ``$XDG_CACHE_HOME/lsn_ros/data`` or
``~/.cache/lsn_ros/data``):

- into ``<file>.part`` first; the final name appears only by an atomic rename once the
  whole file has the recorded sha256, so a final file is never half-written;
- an interrupted download keeps its ``.part`` and the next fetch resumes it (HTTP
  ``Range``, or an offset for ``file://``); a download that ends with the wrong sha256,
  ends short of, or grows past the recorded size, is deleted and refused with one line;
- one fetch at a time per folder (an ``flock`` on the folder).

:func:`find` is the one place that says where a dataset is: ``$LSN_ROS_DATA``, then
``../shared/data`` beside the repository (this project's development machines), then the
default fetch cache. A file found with the wrong sha256 is refused (never silently used).

No rclpy, no torch: the test suite imports this to decide whether the data tests run.
"""
from __future__ import annotations

import argparse
from dataclasses import dataclass
import fcntl
import hashlib
import http.client
import os
from pathlib import Path
import sys
from typing import Callable, Iterator
import urllib.error
import urllib.parse
import urllib.request

__all__ = ['DATASETS', 'Dataset', 'FetchError', 'cache_dir', 'candidates', 'fetch', 'find',
           'fetch_command']

ENV = 'LSN_ROS_DATA'
# this project's development machines keep the datasets beside the checkout
SHARED_DATA = Path(__file__).resolve().parents[2].parent / 'shared' / 'data'
CHUNK = 1 << 16
TIMEOUT_S = 60.0


class FetchError(ValueError):
    """A dataset could not be fetched or a file found is not the recorded one."""


@dataclass(frozen=True)
class Dataset:
    """A public file: where it comes from and what it must be."""

    name: str
    file: str
    url: str
    sha256: str
    size: int
    about: str


# The URL is the file ``Ev-Objects.zip`` at the root of the TactileSGNet repository
# (github.com/clear-nus/TactileSGNet), pinned to a commit that holds it (seen in an index
# of that repository; the bytes behind it could not be downloaded from this project's
# machines, which have no internet). The sha256 and size are those of the copy this project
# was developed with. If GitHub serves other bytes, fetch refuses them: correct the URL
# here (or pass ``--url``), never the hash. The branch form is
# https://github.com/clear-nus/TactileSGNet/raw/master/Ev-Objects.zip
EV_OBJECTS_URL = ('https://github.com/clear-nus/TactileSGNet/raw/'
                  'bdb527b785a3714a482969499bdf771696244198/Ev-Objects.zip')

DATASETS: dict[str, Dataset] = {
    'ev-objects': Dataset(
        name='ev-objects', file='Ev-Objects.zip', url=EV_OBJECTS_URL,
        sha256='bd8e828064a85c4fc6567789283198ff0b92384ef58aeb2366fa36a963ded867',
        size=1718418,
        about='NeuTouch Objects-v0, TactileSGNet release (720 grasps, 36 objects)'),
}


def _dataset(name: str) -> Dataset:
    try:
        return DATASETS[name]
    except KeyError:
        raise FetchError(f'unknown dataset {name!r} (known: {", ".join(DATASETS)})') from None


def fetch_command(name: str) -> str:
    """The command that makes ``name`` available (for messages)."""
    return f'lsn-ros data fetch {name}'


def cache_dir() -> Path:
    """Where :func:`fetch` puts files: ``$LSN_ROS_DATA``, else the user's cache."""
    env = os.environ.get(ENV)
    if env:
        return Path(env).expanduser()
    base = os.environ.get('XDG_CACHE_HOME') or os.path.join(os.path.expanduser('~'), '.cache')
    return Path(base) / 'lsn_ros' / 'data'


def candidates(name: str) -> list[Path]:
    """The paths :func:`find` looks at for ``name``, in order."""
    ds = _dataset(name)
    dirs: list[Path] = []
    if os.environ.get(ENV):
        dirs.append(Path(os.environ[ENV]).expanduser())
    dirs.append(SHARED_DATA)
    base = os.environ.get('XDG_CACHE_HOME') or os.path.join(os.path.expanduser('~'), '.cache')
    dirs.append(Path(base) / 'lsn_ros' / 'data')
    out: list[Path] = []
    for d in dirs:
        if d / ds.file not in out:
            out.append(d / ds.file)
    return out


def sha256_of(path: Path | str) -> str:
    h = hashlib.sha256()
    with open(path, 'rb') as f:
        for chunk in iter(lambda: f.read(1 << 20), b''):
            h.update(chunk)
    return h.hexdigest()


def _check(path: Path, ds: Dataset) -> str | None:
    """Why ``path`` is not ``ds`` (size, then sha256), or None."""
    size = path.stat().st_size
    if size != ds.size:
        return f'{size} bytes, expected {ds.size}'
    got = sha256_of(path)
    if got != ds.sha256:
        return f'sha256 {got}, expected {ds.sha256}'
    return None


def find(name: str) -> Path | None:
    """The verified local file of dataset ``name`` (first of :func:`candidates` that
    exists), or ``None`` when none exists.

    Raises:
        FetchError: the first file found is not the recorded one (size or sha256).
    """
    ds = _dataset(name)
    for path in candidates(name):
        if path.is_file():
            why = _check(path, ds)
            if why is not None:
                raise FetchError(f'{path}: not the {ds.name} release ({why}); remove it and '
                                 f'run `{fetch_command(name)}`')
            return path
    return None


def _open(url: str, offset: int
          ) -> tuple[Iterator[bytes], bool, int | None, Callable[[], None]]:
    """Chunks of ``url`` from byte ``offset``: (chunks, resumed, total, close). ``resumed``
    is False when the server ignored the offset and sends the whole file; ``total`` is the
    whole file's length as the source declares it (None: not declared)."""
    parts = urllib.parse.urlsplit(url)
    if parts.scheme == 'file':
        f = open(urllib.request.url2pathname(parts.path), 'rb')
        total = os.fstat(f.fileno()).st_size
        f.seek(offset)
        return iter(lambda: f.read(CHUNK), b''), True, total, f.close
    if parts.scheme not in ('http', 'https'):
        raise FetchError(f'{url}: unsupported URL scheme (http, https or file)')
    req = urllib.request.Request(url, headers={'User-Agent': 'lsn_ros-data-fetch'})
    if offset:
        req.add_header('Range', f'bytes={offset}-')
    resp = urllib.request.urlopen(req, timeout=TIMEOUT_S)  # noqa: S310 - scheme checked
    resumed = offset > 0 and resp.status == 206
    length = resp.headers.get('Content-Length')
    total = None
    if length is not None and length.isdigit():
        total = int(length) + (offset if resumed else 0)
    return iter(lambda: resp.read(CHUNK), b''), resumed, total, resp.close


def fetch(name: str, *, url: str | None = None, dest: Path | str | None = None,
          log: Callable[[str], None] | None = None) -> Path:
    """Make dataset ``name`` available in ``dest`` (default :func:`cache_dir`) and return
    its path, downloading (or resuming) only when no verified copy is there.

    Args:
        name: a key of :data:`DATASETS`.
        url: download from here instead of the recorded URL (a mirror, a ``file://``
            copy); the recorded sha256 is checked all the same.
        dest: target folder.
        log: called with one line per step (default: nothing).

    Raises:
        FetchError: the download failed (the ``.part`` is kept to resume) or gave other
            bytes than recorded (nothing is kept).
    """
    ds = _dataset(name)
    url = url or ds.url
    say = log or (lambda _m: None)
    dest = Path(dest) if dest is not None else cache_dir()
    try:
        dest.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise FetchError(f'cannot create {dest}: {e.strerror}; set {ENV} to a writable '
                         'folder') from None
    final, part = dest / ds.file, dest / (ds.file + '.part')
    lock = os.open(dest, os.O_RDONLY)
    try:
        fcntl.flock(lock, fcntl.LOCK_EX)   # a second fetch waits, then finds the file
        return _fetch_locked(ds, url, dest, final, part, say)
    finally:
        os.close(lock)   # releases the lock


def _fetch_locked(ds: Dataset, url: str, dest: Path, final: Path, part: Path,
                  say: Callable[[str], None]) -> Path:
    """The fetch, under the folder lock."""
    if final.is_file():
        why = _check(final, ds)
        if why is None:
            say(f'{final}: present, sha256 ok')
            return final
        say(f'{final}: {why}; downloading it again')
    offset = part.stat().st_size if part.is_file() else 0
    if offset > ds.size:
        part.unlink()
        offset = 0
    chunks, offset, total, close = _open_checked(ds, url, dest, part, offset)
    say(f'{url} -> {final}' + (f' (resuming at {offset} bytes)' if offset else ''))
    n = _write_part(url, part, chunks, offset, ds.size, close)
    _check_part(ds, url, part, n, total)
    os.replace(part, final)
    _fsync_dir(dest)
    say(f'{final}: sha256 ok')
    return final


def _open_checked(ds: Dataset, url: str, dest: Path, part: Path, offset: int
                  ) -> tuple[Iterator[bytes], int, int | None, Callable[[], None]]:
    """:func:`_open` from ``offset``: ``(chunks, offset, total, close)``, ``offset`` 0 when
    the source sends the whole file.

    Raises:
        FetchError: the source cannot be opened, or declares another size than the
            release (the ``.part`` is removed).
    """
    try:
        chunks, resumed, total, close = _open(url, offset)
    except FetchError:
        raise
    except (OSError, http.client.HTTPException, ValueError) as e:  # URLError is OSError
        raise FetchError(f'cannot download {url}: {_reason(e)}; retry (a partial '
                         f'download resumes), pass --url, or put {ds.file} in {dest}'
                         ) from None
    if offset and not resumed:
        offset = 0
    if total is not None and total != ds.size:
        close()
        if part.is_file():
            part.unlink()
        raise FetchError(f'{url}: serves {total} bytes, the {ds.name} release has {ds.size}: '
                         'refused (nothing kept); check the URL')
    return chunks, offset, total, close


def _write_part(url: str, part: Path, chunks: Iterator[bytes], offset: int, size: int,
                close: Callable[[], None]) -> int:
    """Write ``chunks`` into ``part`` from ``offset``, stopping past ``size`` bytes; fsync;
    ``close`` the source. Returns the bytes the source gave (``offset`` included).

    Raises:
        FetchError: the download broke off (the ``.part`` is kept to resume).
    """
    n = offset
    try:
        with open(part, 'r+b' if offset else 'wb') as f:
            f.seek(offset)
            f.truncate()
            for chunk in chunks:
                n += len(chunk)
                if n > size:
                    break
                f.write(chunk)
            f.flush()
            os.fsync(f.fileno())
    except (OSError, http.client.HTTPException) as e:
        raise FetchError(f'download of {url} interrupted at {n} bytes: {_reason(e)}; '
                         f'run the fetch again to resume ({part.name} kept)') from None
    finally:
        close()
    return n


def _check_part(ds: Dataset, url: str, part: Path, n: int, total: int | None) -> None:
    """Raise :class:`FetchError` unless the ``n`` bytes of ``part`` are the release (its
    size and sha256); a ``.part`` that cannot become it is removed."""
    if n > ds.size:
        part.unlink()
        raise FetchError(f'{url}: more than the recorded {ds.size} bytes: not the '
                         f'{ds.name} release; refused (nothing kept)')
    if n < ds.size and total is not None:
        raise FetchError(f'download of {url} interrupted at {n} of {total} bytes; run the '
                         f'fetch again to resume ({part.name} kept)')
    if n < ds.size:
        part.unlink()
        raise FetchError(f'{url}: ends at {n} of the recorded {ds.size} bytes: not the '
                         f'{ds.name} release; refused (nothing kept)')
    got = sha256_of(part)
    if got != ds.sha256:
        part.unlink()
        raise FetchError(f'{url}: sha256 {got} is not the recorded {ds.sha256}: '
                         'refused (nothing kept); check the URL')


def _reason(e: BaseException) -> str:
    r = getattr(e, 'reason', None)
    if isinstance(e, urllib.error.HTTPError):
        return f'HTTP {e.code} {e.reason}'
    return str(r if r is not None else (getattr(e, 'strerror', None) or e))


def _fsync_dir(d: Path) -> None:
    fd = os.open(d, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


# --------------------------------------------------------------------------- CLI
def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest='action', required=True, metavar='ACTION')
    p = sub.add_parser('fetch', help='download a dataset into the data cache (sha256 checked)')
    p.add_argument('name', choices=sorted(DATASETS))
    p.add_argument('--url', default=None, help='download from this URL instead (a mirror or '
                   'a file:// copy; the recorded sha256 is still checked)')
    p.add_argument('--dir', default=None, help=f'target folder (default: ${ENV} or '
                   '~/.cache/lsn_ros/data)')
    p = sub.add_parser('path', help='print where a dataset is (exit 1 if nowhere)')
    p.add_argument('name', choices=sorted(DATASETS))
    sub.add_parser('list', help='the datasets this command knows')


def run(args: argparse.Namespace) -> int:
    try:
        if args.action == 'list':
            for ds in DATASETS.values():
                print(f'{ds.name}\t{ds.file}\t{ds.size} bytes\t{ds.about}\t{ds.url}')
            return 0
        if args.action == 'path':
            found = find(args.name)
            if found is None:
                print(f'lsn-ros data: {args.name} not found (looked at: '
                      f'{", ".join(map(str, candidates(args.name)))}); run '
                      f'`{fetch_command(args.name)}`', file=sys.stderr)
                return 1
            print(found)
            return 0
        path = fetch(args.name, url=args.url, dest=args.dir,
                     log=lambda m: print(m, file=sys.stderr))
    except FetchError as exc:
        print(f'lsn-ros data: error: {exc}', file=sys.stderr)
        return 2
    print(path)
    return 0
