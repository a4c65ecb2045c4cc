"""Packaging: lsn_ros ships like a released ROS package: LICENSE, a package.xml that names every
dependency, params files in sync with the declared parameters, a launch file that names
only what exists, and node executables only where ``ros2 run`` looks (not on PATH).

``launch`` / ``launch_ros`` do not come from pip here, so the launch file is checked from
its syntax tree; the params files start the real nodes.
"""
from __future__ import annotations

import ast
from pathlib import Path
import re
import subprocess
import sys
import xml.etree.ElementTree as ET

import pytest
import yaml

from helpers.scripts import load_script

ROOT = Path(__file__).resolve().parent.parent
CONFIG = ROOT / 'config'
LAUNCH = ROOT / 'launch' / 'lsn_ros.launch.py'
TWO_GRIPPERS = ROOT / 'launch' / 'two_grippers.launch.py'
OWN = {'lsn_ros', 'msg_adapters'}

#: import name -> rosdep key in package.xml
ROSDEP_KEYS = {
    'rclpy': 'rclpy', 'rcl_interfaces': 'rcl_interfaces',
    'builtin_interfaces': 'builtin_interfaces', 'std_msgs': 'std_msgs',
    'sensor_msgs': 'sensor_msgs', 'diagnostic_msgs': 'diagnostic_msgs',
    'std_srvs': 'std_srvs', 'rosgraph_msgs': 'rosgraph_msgs',
    'ament_index_python': 'ament_index_python', 'launch': 'launch',
    'launch_ros': 'launch_ros', 'numpy': 'python3-numpy', 'yaml': 'python3-yaml',
    'tqdm': 'python3-tqdm', 'matplotlib': 'python3-matplotlib',
    'sklearn': 'python3-sklearn', 'scipy': 'python3-scipy', 'torch': 'python3-pytorch-pip',
}
#: imports without a rosdep key (package.xml says why): pip name pinned in requirements*
PIP_ONLY = {'rosbags': 'rosbags', 'threadpoolctl': 'threadpoolctl',
            'torch_geometric': 'torch-geometric'}


make_config = load_script('make_config')


def _third_party_imports(files) -> dict[str, set[str]]:
    found: dict[str, set[str]] = {}
    for f in files:
        for node in ast.walk(ast.parse(f.read_text(), str(f))):
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names = [node.module]
            else:
                continue
            for name in names:
                top = name.split('.')[0]
                if top not in sys.stdlib_module_names and top not in OWN:
                    found.setdefault(top, set()).add(str(f.relative_to(ROOT)))
    return found


def _package_xml_depends() -> set[str]:
    root = ET.parse(ROOT / 'package.xml').getroot()
    return {e.text.strip() for e in root if e.tag.endswith('depend') and e.text}


def _pinned_requirements() -> dict[str, str]:
    pins = {}
    for req in ('requirements.txt', 'requirements-test.txt'):
        for line in (ROOT / req).read_text().splitlines():
            m = re.match(r'^([A-Za-z0-9_.\-]+)==(\S+)', line.strip())
            if m:
                pins[m.group(1).lower()] = m.group(2)
    return pins


# --------------------------------------------------------------------------- metadata
def test_license_is_the_apache_2_text_package_xml_declares():
    text = (ROOT / 'LICENSE').read_text()
    assert 'Apache License' in text and 'Version 2.0, January 2004' in text
    assert 'TERMS AND CONDITIONS FOR USE, REPRODUCTION, AND DISTRIBUTION' in text
    assert 'END OF TERMS AND CONDITIONS' in text and len(text) > 10_000
    root = ET.parse(ROOT / 'package.xml').getroot()
    assert root.findtext('license') == 'Apache-2.0'


def test_package_xml_names_every_third_party_import():
    """An import scan of the package (and the launch file): each third-party module is a
    package.xml dependency through its rosdep key, or, where no key exists, a pinned pip
    requirement."""
    files = [*(ROOT / 'lsn_ros').rglob('*.py'), *(ROOT / 'msg_adapters').rglob('*.py'),
             *(ROOT / 'launch').glob('*.launch.py')]
    imports = _third_party_imports(files)
    assert {'rclpy', 'torch', 'rosbags', 'numpy', 'rcl_interfaces'} <= set(imports)
    depends, pins = _package_xml_depends(), _pinned_requirements()
    unknown = {m: sorted(f)[:3] for m, f in imports.items()
               if m not in ROSDEP_KEYS and m not in PIP_ONLY}
    assert not unknown, (f'new third-party imports {unknown}: add their rosdep key to '
                         'package.xml (or the pip pin to requirements*.txt) and to this test')
    missing = sorted(f'{ROSDEP_KEYS[m]} (import {m})' for m in imports
                     if m in ROSDEP_KEYS and ROSDEP_KEYS[m] not in depends)
    assert not missing, f'package.xml lacks {missing}'
    unpinned = sorted(PIP_ONLY[m] for m in imports if m in PIP_ONLY
                      and PIP_ONLY[m].lower() not in pins)
    assert not unpinned, f'not pinned (==) in requirements*.txt: {unpinned}'


def test_setup_puts_only_lsn_ros_on_path_for_pip():
    """pip builds (wheel, editable wheel) install one console script, ``lsn-ros``; the
    colcon commands also get the node executables (setup.cfg sends them to
    lib/lsn_ros/, where ``ros2 run`` looks)."""
    code = ('import sys, setuptools; seen = {}\n'
            'setuptools.setup = lambda **kw: seen.update(kw)\n'
            'sys.argv = ["setup.py", sys.argv[1]]\n'
            'exec(open("setup.py").read())\n'
            'print(sorted(s.split("=")[0].strip() for s in '
            'seen["entry_points"]["console_scripts"]))')
    got = {}
    for cmd in ('bdist_wheel', 'editable_wheel', 'dist_info', 'install', 'develop'):
        out = subprocess.run([sys.executable, '-c', code, cmd], cwd=ROOT, capture_output=True,
                             text=True, timeout=60)
        assert out.returncode == 0, out.stderr
        got[cmd] = ast.literal_eval(out.stdout.strip())
    for cmd in ('bdist_wheel', 'editable_wheel', 'dist_info'):
        assert got[cmd] == ['lsn-ros'], (cmd, got[cmd])
    for cmd in ('install', 'develop'):
        assert got[cmd] == sorted(['lsn-ros', *make_config.NODES, 'replay', 'perception',
                                   'managed_classifier', 'managed_slip_detector']), \
            (cmd, got[cmd])
    from lsn_ros.nodes import run
    assert set(run.NODES) == _node_scripts(), 'lsn-ros run and setup.py name other nodes'
    cfg = (ROOT / 'setup.cfg').read_text()
    assert 'install_scripts=$base/lib/lsn_ros' in cfg and 'script_dir=$base/lib/lsn_ros' in cfg


def test_this_pip_install_has_no_node_executables_on_path():
    """The venv's bin/ (the editable pip install of this checkout) holds ``lsn-ros`` and
    none of the generic node names."""
    bindir = Path(sys.executable).parent
    assert (bindir / 'lsn-ros').is_file()
    for exe in ('classifier', 'slip_detector', 'replay', 'perception', 'managed_classifier'):
        assert not (bindir / exe).exists(), f'{bindir / exe} is on PATH'


@pytest.mark.ros
def test_lsn_ros_run_starts_a_node_in_pip_mode(domain_id, tmp_path):
    """With no node executable on PATH, the installed ``lsn-ros`` console script still
    starts nodes: ``lsn-ros run replay`` with nobody subscribing refuses after its wait
    (exit 2, one line), i.e. the command reached the node's own main."""
    import numpy as np

    from lsn_ros import rosenv
    from lsn_ros.data import bags
    from msg_adapters.events import make_events
    bag = tmp_path / 'bag'
    t0 = 1_700_000_000 * 10**9
    bags.write_event_bag(bag, make_events(t0 + np.arange(20) * 1_000_000, np.arange(20) % 39,
                                          np.arange(20) % 2))
    exe = Path(sys.executable).parent / 'lsn-ros'
    out = subprocess.run([str(exe), 'run', 'replay', '--ros-args', '-p', f'bag:={bag}',
                          '-p', 'wait_timeout_s:=0.3'], env=rosenv.loopback_env(domain_id),
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 2, out.stdout + out.stderr
    assert out.stderr.count('no subscriber within wait_timeout_s') == 1, out.stderr


# --------------------------------------------------------------------------- params files
@pytest.mark.parametrize('stem', sorted(make_config.NODES))
def test_params_file_in_sync_with_declared_parameters(stem):
    """config/<node>.yaml is what scripts/make_config.py writes from the PARAMS: every
    declared parameter, with its default and type, and nothing else."""
    path = CONFIG / f'{stem}.yaml'
    assert path.is_file(), f'{path} missing: python scripts/make_config.py'
    assert path.read_text() == make_config.render(stem), \
        f'{path} is out of date: run python scripts/make_config.py'
    node, module = make_config.NODES[stem]
    doc = yaml.safe_load(path.read_text())
    assert list(doc) == [f'/**/{node}'] and list(doc[f'/**/{node}']) == ['ros__parameters']
    values = doc[f'/**/{node}']['ros__parameters']
    declared = {p.name: p for p in make_config.node_params(module)}
    listed = {n for n, p in declared.items() if make_config.yaml_value(p.default) is not None}
    assert set(values) == listed
    assert 'checkpoint' in values and 'exit_after_s' in values
    for name, value in values.items():
        default = declared[name].default
        assert type(value) is type(default) or (
            isinstance(default, tuple) and isinstance(value, list)), (name, value, default)
        assert value == (list(default) if isinstance(default, tuple) else default), name


def test_yaml_values_keep_their_ros_types():
    """A float default must stay a double in ROS (``1.0``, ``1.0e-09``), never an int."""
    for value, text in ((1.0, '1.0'), (0.05, '0.05'), (1e-9, '1.0e-09'), (1e9, '1000000000.0'),
                        (3, '3'), (True, 'true'), ('', "''"), ("it's", "'it''s'"),
                        (['a', 'b'], "['a', 'b']")):
        assert make_config.yaml_value(value) == text
        assert yaml.safe_load(text) == value
    assert make_config.yaml_value([]) is None


def _node_run(stem: str, params_file: Path, env: dict, *extra: str) -> subprocess.Popen:
    from lsn_ros.nodes.probe import node_command
    cmd = node_command(make_config.NODES[stem][0])
    cmd += ['--ros-args', '--params-file', str(params_file), '-p', 'exit_after_s:=1.0',
            *extra]
    return subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True)


def _out_of_range_copy(stem: str, tmp_path: Path) -> tuple[Path, str]:
    """A copy of the params file with one writable or read-only ranged parameter set
    below its range: a node that reads the file must refuse to start naming it."""
    _, module = make_config.NODES[stem]
    p = next(p for p in make_config.node_params(module) if p.lo is not None
             and isinstance(p.default, int) and not isinstance(p.default, bool) and p.lo >= 1)
    text = (CONFIG / f'{stem}.yaml').read_text()
    line = f'    {p.name}: {make_config.yaml_value(p.default)}\n'
    assert line in text
    bad = tmp_path / f'bad_{stem}.yaml'
    bad.write_text(text.replace(line, f'    {p.name}: {int(p.lo) - 1}\n'))
    return bad, p.name


@pytest.mark.ros
@pytest.mark.slow
def test_params_files_start_the_real_nodes(domain_id, tmp_path):
    """Each node starts from its shipped params file (also under a namespace: the
    ``/**/`` key) and exits 0 after its timed run; a copy with one value out of range
    makes it refuse with exit 2 naming that parameter, so the file is really read."""
    from lsn_ros import rosenv
    env = rosenv.loopback_env(domain_id)
    runs = {}
    for stem in sorted(make_config.NODES):
        runs[(stem, 'plain')] = _node_run(stem, CONFIG / f'{stem}.yaml', env)
        bad, name = _out_of_range_copy(stem, tmp_path)
        runs[(stem, name)] = _node_run(stem, bad, env, '-r', '__ns:=/left_hand')
    for (stem, what), proc in runs.items():
        out, _ = proc.communicate(timeout=180)
        assert 'Traceback' not in out, out[-3000:]
        if what == 'plain':
            assert proc.returncode == 0, f'{stem} with its params file:\n{out[-3000:]}'
        else:
            assert proc.returncode == 2, f'{stem} ignored {what} from the file:\n{out[-3000:]}'
            assert what in out and 'cannot start' in out, out[-3000:]


# --------------------------------------------------------------------------- launch file
def _kw(call: ast.Call) -> dict[str, ast.AST]:
    return {k.arg: k.value for k in call.keywords if k.arg}


def _call_name(call: ast.Call) -> str:
    f = call.func
    return f.id if isinstance(f, ast.Name) else getattr(f, 'attr', '')


def _constants(node: ast.AST) -> list[str]:
    return [n.value for n in ast.walk(node) if isinstance(n, ast.Constant)
            and isinstance(n.value, str)]


def _node_scripts() -> set[str]:
    tree = ast.parse((ROOT / 'setup.py').read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.Assign) and any(
                isinstance(t, ast.Name) and t.id == 'NODE_SCRIPTS' for t in node.targets):
            return {s.split('=')[0].strip() for s in ast.literal_eval(node.value)}
    raise AssertionError('setup.py has no NODE_SCRIPTS')


def _module_constant(tree: ast.Module, name: str):
    for node in tree.body:
        if isinstance(node, ast.Assign) and any(
                isinstance(t, ast.Name) and t.id == name for t in node.targets):
            return ast.literal_eval(node.value)
        if isinstance(node, ast.Assign) and any(
                isinstance(t, ast.Tuple) and name in [e.id for e in t.elts
                                                      if isinstance(e, ast.Name)]
                for t in node.targets):
            t = next(t for t in node.targets if isinstance(t, ast.Tuple))
            names = [e.id for e in t.elts]
            return ast.literal_eval(node.value)[names.index(name)]
    raise AssertionError(f'no module constant {name}')


def _function(tree: ast.Module, name: str) -> ast.FunctionDef:
    return next(n for n in tree.body if isinstance(n, ast.FunctionDef) and n.name == name)


def _strings(node: ast.AST, variables: dict[str, list[str]]) -> list[str]:
    """A str constant, or an f-string over ``variables`` expanded for every value."""
    if isinstance(node, ast.Constant) and isinstance(node.value, str):
        return [node.value]
    if not isinstance(node, ast.JoinedStr):
        return []
    out = ['']
    for part in node.values:
        if isinstance(part, ast.Constant):
            out = [o + part.value for o in out]
        elif isinstance(part.value, ast.Name) and part.value.id in variables:
            out = [o + v for o in out for v in variables[part.value.id]]
        else:
            return []
    return out


def _declared_args(tree: ast.Module, variables: dict[str, list[str]]) -> set[str]:
    calls = [c for c in ast.walk(tree) if isinstance(c, ast.Call)
             and _call_name(c) == 'DeclareLaunchArgument' and c.args]
    return {s for c in calls for s in _strings(c.args[0], variables)}


def _read_args(tree: ast.Module, variables: dict[str, list[str]]) -> set[str]:
    calls = [c for c in ast.walk(tree) if isinstance(c, ast.Call)
             and _call_name(c) == 'LaunchConfiguration' and c.args]
    return {s for c in calls for s in _strings(c.args[0], variables)}


def test_launch_file_starts_only_existing_executables_with_their_configs():
    """lsn_ros.launch.py: every executable it can start (plain, managed, perception) is
    a node executable of setup.py; its nodes are the params files' nodes; every .yaml it
    names exists in config/ (installed by setup.py)."""
    tree = ast.parse(LAUNCH.read_text(), str(LAUNCH))
    funcs = [n.name for n in tree.body if isinstance(n, ast.FunctionDef)]
    assert 'generate_launch_description' in funcs
    imported = {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)}
    assert 'launch_ros.actions' in imported
    exes = _node_scripts()
    nodes = _module_constant(tree, 'NODES')
    assert sorted(nodes) == sorted(make_config.NODES)
    perception = _module_constant(tree, 'PERCEPTION')
    assert perception in exes
    for name, (plain, managed, params_file) in nodes.items():
        for exe in (plain, managed):
            assert exe in exes, f'launch names executable {exe!r}; setup.py has {sorted(exes)}'
        assert params_file == f'{name}.yaml' and (CONFIG / params_file).is_file()
        doc = yaml.safe_load((CONFIG / params_file).read_text())
        assert f'/**/{name}' in doc
    # every Node / LifecycleNode: package lsn_ros, executable from NODES / PERCEPTION
    starts = [c for c in ast.walk(tree) if isinstance(c, ast.Call)
              and _call_name(c) in ('Node', 'LifecycleNode')]
    assert {_call_name(c) for c in starts} == {'Node', 'LifecycleNode'}
    for c in starts:
        kw = _kw(c)
        assert kw['package'].value == 'lsn_ros'
        exe = kw['executable']
        assert (isinstance(exe, ast.Constant) and exe.value in exes) or (
            isinstance(exe, ast.Name) and exe.id in ('plain', 'managed', 'PERCEPTION')), \
            ast.dump(exe)
    yamls = [c for c in _constants(tree) if c.endswith('.yaml')]
    assert yamls and all((CONFIG / y).is_file() for y in yamls), yamls
    setup_text = (ROOT / 'setup.py').read_text()
    assert "'/config', _files('config/*.yaml')" in setup_text
    assert "'/launch', _files('launch/*.launch.py')" in setup_text


def test_launch_file_reads_declared_arguments_and_sets_declared_parameters():
    """lsn_ros.launch.py: each node's config/<name>.yaml is the default of a declared
    ``<name>_params`` argument; every launch argument it reads is declared; every
    parameter it sets is one both nodes declare."""
    tree = ast.parse(LAUNCH.read_text(), str(LAUNCH))
    nodes = _module_constant(tree, 'NODES')
    variables = {'n': sorted(nodes)}
    declared = _declared_args(tree, variables)
    arguments = {a[0] for a in _module_constant(tree, 'ARGUMENTS')}
    declared |= arguments
    for name in nodes:
        assert {f'enable_{name}', f'{name}_checkpoint'} <= arguments
        assert f'{name}_params' in declared
        (call,) = [c for c in ast.walk(tree) if isinstance(c, ast.Call)
                   and _call_name(c) == 'DeclareLaunchArgument' and c.args
                   and _strings(c.args[0], {}) == [f'{name}_params']]
        default = _constants(_kw(call)['default_value'])
        assert f'{name}.yaml' in default and 'config' in _constants(tree), default
    fn = _function(tree, '_nodes')
    subs = {s for n in ast.walk(fn) if isinstance(n, ast.Subscript)
            and isinstance(n.value, ast.Name) and n.value.id == 'arg'
            for s in _strings(n.slice, variables)}
    assert subs and subs <= arguments, sorted(subs - arguments)
    assert _read_args(tree, variables) <= declared
    # parameters set: keys of the dicts in _nodes, shared['...'] and the overrides table
    overrides = _module_constant(tree, 'SHARED_OVERRIDES')
    assert set(overrides) <= arguments
    set_params = set(overrides.values()) | set(_module_constant(tree, 'LIST_PARAMS'))
    for n in ast.walk(fn):
        if isinstance(n, ast.Dict):
            set_params |= {k.value for k in n.keys if isinstance(k, ast.Constant)}
        if isinstance(n, ast.Subscript) and isinstance(n.value, ast.Name) and \
                n.value.id == 'shared':
            set_params |= set(_strings(n.slice, variables))
    assert 'checkpoint' in set_params and 'input_type' in set_params
    for name, (_, module) in make_config.NODES.items():
        params = {p.name for p in make_config.node_params(module)} | {'use_sim_time'}
        assert set_params <= params, f'{name} declares no {sorted(set_params - params)}'


def test_two_grippers_launch_includes_the_main_launch_file_with_its_arguments():
    """two_grippers.launch.py includes lsn_ros.launch.py once per namespace, passing
    only arguments that file declares, with every argument it reads declared itself."""
    tree = ast.parse(TWO_GRIPPERS.read_text(), str(TWO_GRIPPERS))
    main = ast.parse(LAUNCH.read_text(), str(LAUNCH))
    main_args = _declared_args(main, {'n': sorted(make_config.NODES)}) | {
        a[0] for a in _module_constant(main, 'ARGUMENTS')}
    sides = _module_constant(tree, 'SIDES')
    assert len(set(sides.values())) == 2, 'two distinct namespaces'
    shared, per_side = _module_constant(tree, 'SHARED'), _module_constant(tree, 'PER_SIDE')
    assert {'namespace', *shared, *per_side} <= main_args, \
        sorted({'namespace', *shared, *per_side} - main_args)
    assert {'global_frames', 'classifier_params', 'slip_detector_params'} <= set(per_side)
    variables = {'side': sorted(sides), 'name': sorted(per_side)}
    declared = _declared_args(tree, variables)
    assert {f'{s}_{n}' for s in sides for n in per_side} | set(shared) <= declared
    assert 'lsn_ros.launch.py' in _constants(tree) and LAUNCH.is_file()
    yamls = [c for c in _constants(tree) if c.endswith('.yaml')]
    assert yamls and all((CONFIG / y).is_file() for y in yamls), yamls


def test_the_package_names_no_issue_numbers():
    """Docstrings and comments state what the code promises; which issue asked for it
    belongs in commits and docs, not in the code a reader has without the tracker."""
    pat = re.compile(r'\bissues? [0-9]+\b', re.IGNORECASE)
    hits = [f'{f.relative_to(ROOT)}:{i}' for d in ('lsn_ros', 'msg_adapters', 'test')
            for f in sorted((ROOT / d).rglob('*.py'))
            for i, line in enumerate(f.read_text().splitlines(), 1) if pat.search(line)]
    assert not hits, f'issue numbers in the package or its tests: {hits[:10]}'
