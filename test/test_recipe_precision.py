"""``lsn_ros.recipe``: the default training precision follows the hardware: bf16 only where the
CPU computes it natively, fp32 elsewhere; ``--precision`` forces either; the choice is recorded.

The detection is a pure function of the CPU's flags, so other CPUs are judged here from
their ``/proc/cpuinfo`` text.
"""
from __future__ import annotations

from pathlib import Path
import sys

import pytest
import torch

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from helpers.train_tiny_model import make_tensor_set, TinyRate  # noqa: E402

from lsn_ros.recipe import (choose_precision, cpu_info, native_bf16_features,  # noqa: E402
                            parse_cpuinfo, resolve_precision)
from lsn_ros.train import fit  # noqa: E402

EPYC = """processor\t: 0
vendor_id\t: AuthenticAMD
model name\t: AMD EPYC 7B13
flags\t\t: fpu vme sse sse2 avx avx2 fma bmi2 sha_ni
processor\t: 1
model name\t: AMD EPYC 7B13
flags\t\t: fpu avx512_bf16
"""
SAPPHIRE = """processor\t: 0
model name\t: Intel(R) Xeon(R) Platinum 8481C CPU @ 2.70GHz
flags\t\t: fpu avx2 avx512f avx512bw avx512_bf16 avx512_fp16 amx_bf16 amx_tile amx_int8
"""
GRAVITON3 = """processor\t: 0
BogoMIPS\t: 2100.00
Features\t: fp asimd evtstrm aes pmull sha1 sha2 crc32 atomics sve bf16 i8mm
CPU implementer\t: 0x41
"""


def test_cpuinfo_is_read_from_the_first_processor():
    epyc = parse_cpuinfo(EPYC)
    assert epyc.model == 'AMD EPYC 7B13' and 'avx2' in epyc.flags
    assert 'avx512_bf16' not in epyc.flags  # the second processor's line is not read
    assert epyc.source == '/proc/cpuinfo'
    assert native_bf16_features(parse_cpuinfo(SAPPHIRE).flags) == ('avx512_bf16', 'amx_bf16')
    assert native_bf16_features(parse_cpuinfo(GRAVITON3).flags) == ('bf16',)
    empty = parse_cpuinfo('')
    assert empty.flags == frozenset() and empty.source == 'unavailable' and empty.model


@pytest.mark.parametrize('text, want, feats', [(EPYC, 'fp32', []),
                                               (SAPPHIRE, 'bf16', ['avx512_bf16', 'amx_bf16']),
                                               (GRAVITON3, 'bf16', ['bf16']),
                                               ('', 'fp32', [])])
def test_auto_picks_bf16_only_on_a_cpu_with_native_bf16(text, want, feats):
    c = choose_precision('auto', 'cpu', cpu=parse_cpuinfo(text))
    assert c.precision == want and c.requested == 'auto' and c.features == tuple(feats)
    assert c.reason.startswith('auto: the CPU')
    assert ('no native bf16' in c.reason) == (want == 'fp32')
    d = c.to_dict()
    assert d['precision'] == want and d['features'] == feats and d['device'] == 'cpu'


@pytest.mark.parametrize('text', [EPYC, SAPPHIRE])
@pytest.mark.parametrize('forced', ['fp32', 'bf16'])
def test_an_explicit_precision_is_kept_on_any_cpu(text, forced):
    c = choose_precision(forced, 'cpu', cpu=parse_cpuinfo(text))
    assert c.precision == forced and 'as asked' in c.reason
    assert ('emulated' in c.reason) == (forced == 'bf16' and text is EPYC)
    rec, c2 = resolve_precision({'precision': forced, 'lr': 1.0}, cpu=parse_cpuinfo(text))
    assert rec == {'precision': forced, 'lr': 1.0} and c2 == c


def test_resolve_precision_rewrites_auto_and_keeps_a_missing_key_missing():
    rec, c = resolve_precision({'precision': 'auto'}, cpu=parse_cpuinfo(SAPPHIRE))
    assert rec == {'precision': 'bf16'} and c.requested == 'auto'
    rec, c = resolve_precision({'precision': 'auto'}, cpu=parse_cpuinfo(EPYC))
    assert rec == {'precision': 'fp32'}
    rec, c = resolve_precision({'lr': 0.1}, cpu=parse_cpuinfo(SAPPHIRE))
    assert rec == {'lr': 0.1} and c.precision == 'fp32' and c.requested == 'fp32'
    with pytest.raises(ValueError, match='precision must be one of'):
        choose_precision('fp16', 'cpu')


def test_lif_gnn_family_defaults_to_auto_others_to_fp32():
    from lsn_ros.recipe import resolve_recipe
    from lsn_ros.snn.registry import model_class
    assert resolve_recipe(model_class('hybrid_lif_gnn'))['precision'] == 'auto'
    assert 'precision' not in resolve_recipe(model_class('hybrid_srm_fc'))


def _trained(recipe, seed=5):
    ds = make_tensor_set()
    torch.manual_seed(0)
    m = TinyRate(n_locations=6, n_channels=2, n_steps=10, n_classes=3)
    h = fit(m, ds.subset(range(0, 36, 2)), seed=seed, recipe={'epochs': 3, **recipe})
    return m, h


def test_fit_records_the_choice_and_an_explicit_fp32_run_is_bitwise_the_default():
    m0, h0 = _trained({})
    m1, h1 = _trained({'precision': 'fp32'})
    assert all(torch.equal(a, b) for a, b in zip(m0.state_dict().values(),
                                                 m1.state_dict().values()))
    assert [e['loss'] for e in h0.epochs] == [e['loss'] for e in h1.epochs]
    assert h1.precision_choice['precision'] == 'fp32'
    assert h1.precision_choice['requested'] == 'fp32'
    m2, h2 = _trained({'precision': 'auto'})
    here = choose_precision('auto', 'cpu')
    assert h2.recipe['precision'] == here.precision == h2.precision_choice['precision']
    assert h2.precision_choice['requested'] == 'auto'
    assert h2.precision_choice['cpu'] == cpu_info().model
    assert h2.to_dict()['precision_choice'] == h2.precision_choice


def test_bench_models_names_the_cpu_and_the_features_it_used(tmp_path, capsys):
    pytest.importorskip('torch_geometric')
    import json
    from lsn_ros.cli import main
    out = tmp_path / 'pyg.json'
    assert main(['bench', 'models', '--short', '--json', str(out)]) == 0
    text = capsys.readouterr().out
    here = choose_precision('auto', 'cpu')
    assert f'CPU: {cpu_info().model}' in text and 'native bf16 features' in text
    assert f'precision {here.precision}' in text
    rec = json.loads(out.read_text())
    assert rec['cpu'] == cpu_info().model and rec['settings']['precision'] == here.precision
    assert rec['precision_choice'] == here.to_dict()
