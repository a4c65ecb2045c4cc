"""``lsn_ros.data.fetch``: ``lsn-ros data fetch``: a dataset downloaded into the cache only with
its recorded sha256 (atomic rename, resumable, wrong bytes refused with one line and nothing
kept), and ``find`` / the test fixture locating it ($LSN_ROS_DATA, ../shared/data, the fetch
cache; missing: skipped with the fetch command, failed under CI=true). No internet: file:// URLs
and a loopback HTTP server stand in for GitHub."""
from __future__ import annotations

import hashlib
import http.server
import io
from pathlib import Path
import threading
import zipfile

import pytest

from lsn_ros import cli
from lsn_ros.data import fetch


@pytest.fixture
def tiny(tmp_path, monkeypatch):
    """A small zip registered as the ``ev-objects`` dataset (its size and sha256), with a
    cache of its own and no other place to be found."""
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, 'w', zipfile.ZIP_STORED) as zf:
        for i in range(40):
            zf.writestr(f'Ev-Objects/train/sample_{i}_label_{i % 3}.npy', bytes([i]) * 997)
    data = buf.getvalue()
    src = tmp_path / 'upstream' / 'Ev-Objects.zip'
    src.parent.mkdir()
    src.write_bytes(data)
    ds = fetch.Dataset(name='ev-objects', file='Ev-Objects.zip', url=src.as_uri(),
                       sha256=hashlib.sha256(data).hexdigest(), size=len(data), about='test')
    monkeypatch.setitem(fetch.DATASETS, 'ev-objects', ds)
    cache = tmp_path / 'cache'
    monkeypatch.setenv('LSN_ROS_DATA', str(cache))
    monkeypatch.setenv('XDG_CACHE_HOME', str(tmp_path / 'xdg'))
    monkeypatch.setattr(fetch, 'SHARED_DATA', tmp_path / 'no_shared' / 'data')
    return src, data, cache


def _leftovers(cache: Path) -> list[str]:
    return sorted(p.name for p in cache.iterdir() if p.name != 'Ev-Objects.zip')


def test_fetch_downloads_verifies_and_then_reuses(tiny, capsys):
    src, data, cache = tiny
    assert cli.main(['data', 'fetch', 'ev-objects']) == 0
    out = capsys.readouterr()
    got = cache / 'Ev-Objects.zip'
    assert out.out.strip() == str(got) and 'sha256 ok' in out.err
    assert got.read_bytes() == data and _leftovers(cache) == []
    assert fetch.find('ev-objects') == got
    src.unlink()        # a second fetch does not download again (the source is gone)
    assert cli.main(['data', 'fetch', 'ev-objects']) == 0
    assert 'present, sha256 ok' in capsys.readouterr().err
    assert cli.main(['data', 'path', 'ev-objects']) == 0
    assert capsys.readouterr().out.strip() == str(got)


@pytest.mark.parametrize('change', ['flip', 'longer', 'shorter'])
def test_wrong_bytes_are_refused_in_one_line_and_nothing_kept(tiny, capsys, change):
    src, data, cache = tiny
    bad = {'flip': data[:100] + bytes([data[100] ^ 1]) + data[101:],
           'longer': data + b'\0' * 10, 'shorter': data[:-10]}[change]
    src.write_bytes(bad)
    assert cli.main(['data', 'fetch', 'ev-objects']) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith('lsn-ros data: error: ' + src.as_uri())
    assert 'refused (nothing kept)' in err[-1]
    assert ('sha256' in err[-1]) == (change == 'flip')
    assert not (cache / 'Ev-Objects.zip').exists() and _leftovers(cache) == []
    assert fetch.find('ev-objects') is None


def test_partial_download_is_resumed(tiny):
    src, data, cache = tiny
    cache.mkdir()
    (cache / 'Ev-Objects.zip.part').write_bytes(data[:1000])
    log: list[str] = []
    got = fetch.fetch('ev-objects', log=log.append)
    assert got.read_bytes() == data and _leftovers(cache) == []
    assert any('resuming at 1000 bytes' in m for m in log), log


def test_resumed_onto_a_bad_partial_is_refused_then_starts_clean(tiny):
    src, data, cache = tiny
    cache.mkdir()
    (cache / 'Ev-Objects.zip.part').write_bytes(b'x' * 1000)   # not the file's first bytes
    with pytest.raises(fetch.FetchError, match='sha256 .* is not the recorded'):
        fetch.fetch('ev-objects')
    assert _leftovers(cache) == [] and not (cache / 'Ev-Objects.zip').exists()
    assert fetch.fetch('ev-objects').read_bytes() == data


def test_a_corrupt_cached_file_is_replaced_by_fetch_and_refused_by_find(tiny):
    src, data, cache = tiny
    cache.mkdir()
    (cache / 'Ev-Objects.zip').write_bytes(data[:-1] + b'?')
    with pytest.raises(fetch.FetchError, match=r'Ev-Objects.zip: not the ev-objects release '
                       r'\(sha256 .*run `lsn-ros data fetch ev-objects`'):
        fetch.find('ev-objects')
    assert fetch.fetch('ev-objects').read_bytes() == data
    assert fetch.find('ev-objects') == cache / 'Ev-Objects.zip'


def test_unreachable_url_is_one_line(tiny, capsys, tmp_path):
    url = (tmp_path / 'nowhere.zip').as_uri()
    assert cli.main(['data', 'fetch', 'ev-objects', '--url', url]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f'lsn-ros data: error: cannot download {url}')


class _Server(http.server.ThreadingHTTPServer):
    payload = b''
    drop_after: int | None = None     # close the connection after this many body bytes
    honour_range = True
    ranges: list[str] = []


class _Handler(http.server.BaseHTTPRequestHandler):
    def do_GET(self):  # noqa: N802 - http.server's name
        srv, body, start = self.server, self.server.payload, 0
        rng = self.headers.get('Range')
        srv.ranges.append(rng)
        if rng and srv.honour_range:
            start = int(rng.removeprefix('bytes=').rstrip('-'))
            self.send_response(206)
            self.send_header('Content-Range', f'bytes {start}-{len(body) - 1}/{len(body)}')
        else:
            self.send_response(200)
        self.send_header('Content-Length', str(len(body) - start))
        self.end_headers()
        part = body[start:]
        if srv.drop_after is not None:
            part, srv.drop_after = part[:srv.drop_after], None
        self.wfile.write(part)

    def log_message(self, *args):
        pass


@pytest.fixture
def http_server():
    srv = _Server(('127.0.0.1', 0), _Handler)
    srv.ranges = []
    t = threading.Thread(target=srv.serve_forever, daemon=True)
    t.start()
    try:
        yield srv
    finally:
        srv.shutdown()
        srv.server_close()


@pytest.mark.parametrize('honour_range', [True, False])
def test_http_download_cut_mid_way_keeps_the_part_and_resumes(tiny, http_server,
                                                              honour_range):
    src, data, cache = tiny
    http_server.payload, http_server.drop_after = data, 3000
    http_server.honour_range = honour_range        # False: the server restarts from 0
    url = f'http://127.0.0.1:{http_server.server_port}/Ev-Objects.zip'
    with pytest.raises(fetch.FetchError, match='interrupted at 3000 of .* bytes.*to resume'):
        fetch.fetch('ev-objects', url=url)
    assert (cache / 'Ev-Objects.zip.part').stat().st_size == 3000
    assert not (cache / 'Ev-Objects.zip').exists()        # never a half file under the name
    assert fetch.fetch('ev-objects', url=url).read_bytes() == data
    assert http_server.ranges == [None, 'bytes=3000-'] and _leftovers(cache) == []


def test_find_order_env_then_shared_then_cache(tmp_path, monkeypatch):
    real = fetch.DATASETS['ev-objects']
    data = b'z' * 64
    monkeypatch.setitem(fetch.DATASETS, 'ev-objects', fetch.Dataset(
        'ev-objects', real.file, real.url, hashlib.sha256(data).hexdigest(), 64, 'test'))
    env, shared, xdg = tmp_path / 'env', tmp_path / 'shared' / 'data', tmp_path / 'xdg'
    for d in (env, shared, xdg / 'lsn_ros' / 'data'):
        d.mkdir(parents=True)
        (d / real.file).write_bytes(data)
    monkeypatch.setattr(fetch, 'SHARED_DATA', shared)
    monkeypatch.setenv('XDG_CACHE_HOME', str(xdg))
    monkeypatch.setenv('LSN_ROS_DATA', str(env))
    assert fetch.find('ev-objects') == env / real.file
    monkeypatch.delenv('LSN_ROS_DATA')
    assert fetch.find('ev-objects') == shared / real.file
    (shared / real.file).unlink()
    assert fetch.find('ev-objects') == xdg / 'lsn_ros' / 'data' / real.file
    assert fetch.cache_dir() == xdg / 'lsn_ros' / 'data'


def test_missing_dataset_skips_with_the_fetch_command_or_fails_under_ci(tmp_path,
                                                                        monkeypatch):
    import conftest
    monkeypatch.setattr(fetch, 'SHARED_DATA', tmp_path / 'shared' / 'data')
    monkeypatch.setenv('LSN_ROS_DATA', str(tmp_path / 'data'))
    monkeypatch.setenv('XDG_CACHE_HOME', str(tmp_path / 'xdg'))
    monkeypatch.delenv('CI', raising=False)
    with pytest.raises(pytest.skip.Exception, match='run `lsn-ros data fetch ev-objects`'):
        conftest.ev_objects_zip()
    monkeypatch.setenv('CI', 'true')
    with pytest.raises(pytest.fail.Exception, match='CI=true'):
        conftest.ev_objects_zip()


@pytest.fixture
def real_zip() -> Path:
    import conftest
    return conftest.ev_objects_zip()      # skips (CI: fails) naming the fetch command


def test_recorded_hash_is_the_real_release(real_zip, tmp_path):
    """The recorded size and sha256 are those of the real Ev-Objects.zip (wherever the
    suite finds it), fetched through a file:// URL like a download."""
    real = real_zip
    got = fetch.fetch('ev-objects', url=real.as_uri(), dest=tmp_path)
    assert got == tmp_path / 'Ev-Objects.zip' and got.stat().st_size == real.stat().st_size
    with zipfile.ZipFile(got) as zf:
        names = zf.namelist()
    assert sum(n.endswith('.npy') for n in names) == 720


def test_data_list_names_the_recorded_url(capsys):
    assert cli.main(['data', 'list']) == 0
    out = capsys.readouterr().out
    assert 'ev-objects' in out and fetch.EV_OBJECTS_URL in out
    assert fetch.EV_OBJECTS_URL.startswith('https://github.com/clear-nus/TactileSGNet/')
