"""The package builds with colcon as on a Jazzy machine, so ``ros2 run fts_aerial <node>`` works.

A copy of the package source is built in a temporary workspace (build, install and log folders
there too, none in the checkout). The install tree must hold every console script of setup.py
as an executable in ``lib/fts_aerial`` (where ``ros2 run`` looks), every parameter file under
``share/fts_aerial/params`` with its subfolders, package.xml, the LICENSE and the ament index
marker; the installed scripts must run from the install tree.
"""

from __future__ import annotations

import ast
import os
import shutil
import subprocess
import sys
from pathlib import Path

from catkin_pkg.package import parse_package

from conftest import ROOT

PACKAGE = 'fts_aerial'
NODES = {'estimator', 'controller', 'plant', 'recorder', 'replay', 'mavlink_bridge', 'viz'}
TOOLS = {'fts-sim', 'fts-analyze', 'fts-bringup', 'fts-goal'}
SOURCES = ['fts_aerial', 'msg_adapters', 'params', 'resource', 'package.xml', 'setup.py',
           'setup.cfg', 'LICENSE']


def _console_scripts() -> dict[str, str]:
    """setup.py's ``console_scripts``: name -> ``module:function``, read without running it."""
    tree = ast.parse((ROOT / 'setup.py').read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.Dict):
            for key, value in zip(node.keys, node.values):
                if isinstance(key, ast.Constant) and key.value == 'console_scripts':
                    entries = ast.literal_eval(value)
                    return dict((part.strip() for part in e.split('=')) for e in entries)
    raise AssertionError('setup.py names no console_scripts')


def _colcon() -> list[str]:
    """colcon of this interpreter's environment (so the scripts' shebang is this Python)."""
    exe = Path(sys.executable).with_name('colcon')
    assert exe.exists(), 'colcon-common-extensions is not installed (requirements.txt)'
    return [str(exe)]


def _build(tmp_path: Path) -> tuple[Path, Path]:
    """Copy the package into ``tmp_path/src``, build it there; (source copy, install prefix)."""
    src = tmp_path / 'src' / PACKAGE
    src.mkdir(parents=True)
    skip = shutil.ignore_patterns('__pycache__', '*.egg-info', '*.pyc')
    for name in SOURCES:
        path = ROOT / name
        if path.is_dir():
            shutil.copytree(path, src / name, ignore=skip)
        else:
            shutil.copy2(path, src / name)
    # a parameter subfolder (as campaigns may bring) must install with its folder
    deeper = src / 'params' / 'sub' / 'deeper'
    deeper.mkdir(parents=True)
    (deeper / 'extra.yaml').write_text('/fts/x:\n  ros__parameters: {}\n')
    env = dict(os.environ, COLCON_HOME=str(tmp_path / 'colcon_home'), PYTHONDONTWRITEBYTECODE='1')
    env.pop('COLCON_DEFAULTS_FILE', None)
    proc = subprocess.run(
        [*_colcon(), '--log-base', str(tmp_path / 'log'), 'build', '--base-paths',
         str(tmp_path / 'src'), '--build-base', str(tmp_path / 'build'), '--install-base',
         str(tmp_path / 'install'), '--event-handlers', 'console_direct+'],
        cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return src, tmp_path / 'install' / PACKAGE


def _installed_env(prefix: Path) -> dict[str, str]:
    """What ``source install/setup.bash`` sets for this package (its site-packages first)."""
    site = next((prefix / 'lib').glob('python3*/site-packages'))
    env = dict(os.environ)
    env['PYTHONPATH'] = os.pathsep.join([str(site), *filter(None, [env.get('PYTHONPATH')])])
    env['AMENT_PREFIX_PATH'] = os.pathsep.join(
        [str(prefix), *filter(None, [env.get('AMENT_PREFIX_PATH')])])
    return env


def _yaml_under(folder: Path) -> list[Path]:
    return sorted(p.relative_to(folder) for p in folder.rglob('*.yaml'))


def test_colcon_build_installs_nodes_params_and_index(tmp_path):
    """One build, then every check on its install tree."""
    checkout_before = {p.name for p in ROOT.iterdir()}
    src, prefix = _build(tmp_path)
    # the build writes nothing into the checkout; pytest's own cache may appear meanwhile (the
    # live tier, run beside this one by test/suite.py, writes it when it ends)
    assert {p.name for p in ROOT.iterdir()} - checkout_before - {'.pytest_cache'} == set()
    assert not any(src.glob('*.egg-info')) and not (src / 'build').exists()

    scripts = _console_scripts()
    assert NODES | TOOLS <= set(scripts), scripts
    lib = prefix / 'lib' / PACKAGE
    for name in scripts:
        exe = lib / name
        assert exe.is_file() and os.access(exe, os.X_OK), f'{exe} missing or not executable'
        assert exe.read_text().splitlines()[0] == f'#!{sys.executable}', name

    share = prefix / 'share' / PACKAGE
    wanted, installed = _yaml_under(src / 'params'), _yaml_under(share / 'params')
    assert installed == wanted
    assert Path('sub/deeper/extra.yaml') in installed
    for rel in wanted:
        if rel.parts[0] != 'sub':
            assert (share / 'params' / rel).read_bytes() == (ROOT / 'params' / rel).read_bytes()
    assert (share / 'package.xml').read_bytes() == (ROOT / 'package.xml').read_bytes()
    manifest = parse_package(str(share / 'package.xml'))
    manifest.validate()
    assert manifest.name == PACKAGE and [lic.file for lic in manifest.licenses] == ['LICENSE']
    assert (share / 'LICENSE').read_bytes() == (ROOT / 'LICENSE').read_bytes()
    marker = prefix / 'share' / 'ament_index' / 'resource_index' / 'packages' / PACKAGE
    assert marker.is_file()

    # the installed scripts run, and import the package from the install tree, not the checkout
    env = _installed_env(prefix)
    for tool in ('fts-sim', 'fts-goal'):
        proc = subprocess.run([str(lib / tool), '--help'], cwd=tmp_path, env=env,
                              capture_output=True, text=True, timeout=60)
        assert proc.returncode == 0 and 'usage:' in proc.stdout, proc.stdout + proc.stderr
    probe = ('import importlib, sys\n'
             'from importlib.metadata import distribution\n'
             'for ep in distribution("fts_aerial").entry_points:\n'
             '    if ep.group == "console_scripts":\n'
             '        main = ep.load()\n'
             '        print(ep.name, ep.value, sys.modules[main.__module__].__file__)\n')
    proc = subprocess.run([sys.executable, '-c', probe], cwd=tmp_path, env=env,
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    loaded = {line.split()[0]: line.split()[1:] for line in proc.stdout.splitlines()}
    assert set(loaded) == set(scripts)
    for name, (target, module_file) in loaded.items():
        assert target == scripts[name]
        assert Path(module_file).is_relative_to(prefix), (name, module_file)
