"""The pure layers import without rclpy (docs/design.md section 2): core, sim, analysis, bag.

Each import runs in a fresh interpreter, so what the test session itself has loaded does not
hide a module that pulls rclpy in; a failure names the import chain that did.
"""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from conftest import ROOT

PACKAGES = ['fts_aerial.core', 'fts_aerial.sim']
MODULES = ['fts_aerial.analysis', 'fts_aerial.bag']

# Imports ``module`` with an import hook that records, for the first ROS module loaded (rclpy,
# or the message packages and rosidl that need a ROS install), the chain of modules whose
# execution asked for it; prints that chain as JSON (empty: none was loaded).
PROBE = r'''
import builtins, importlib, json, sys
ROS = ('rclpy', 'rosidl_runtime_py', 'rosidl_parser', 'geometry_msgs', 'sensor_msgs',
       'nav_msgs', 'std_msgs', 'diagnostic_msgs', 'builtin_interfaces')
stack, found = [], []
real_import = builtins.__import__


def hooked(name, globals=None, locals=None, fromlist=(), level=0):
    importer = (globals or {}).get('__name__', '?')
    if not found and name.split('.')[0] in ROS and name not in sys.modules:
        found.extend(stack + [importer, name])
    stack.append(importer)
    try:
        return real_import(name, globals, locals, fromlist, level)
    finally:
        stack.pop()


builtins.__import__ = hooked
importlib.import_module(sys.argv[1])
loaded = sorted({m.split('.')[0] for m in sys.modules if m.split('.')[0] in ROS})
chain = []
for name in found:
    if not chain or chain[-1] != name:
        chain.append(name)
print(json.dumps({'loaded': loaded, 'chain': chain}))
'''


def _pure_modules() -> list:
    """Every module of the pure packages, found on disk (new ones are covered too)."""
    names = list(MODULES)
    for package in PACKAGES:
        folder = ROOT.joinpath(*package.split('.'))
        names.append(package)
        names += [f'{package}.{p.stem}' for p in sorted(folder.glob('*.py'))
                  if p.stem not in ('__init__', '__main__')]
    return names


@pytest.mark.parametrize('module', _pure_modules())
def test_imports_without_rclpy(module):
    proc = subprocess.run([sys.executable, '-c', PROBE, module], cwd=ROOT, capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    result = json.loads(proc.stdout.strip().splitlines()[-1])
    assert not result['loaded'], (f'importing {module} loads {", ".join(result["loaded"])} '
                                  f'via {" -> ".join(result["chain"])}')


def test_the_module_list_is_not_empty():
    """The glob found the packages (a moved folder would otherwise pass vacuously)."""
    names = [getattr(n, 'values', [n])[0] for n in _pure_modules()]
    assert 'fts_aerial.core.ftdo' in names and 'fts_aerial.sim.runner' in names


def test_a_core_test_file_runs_without_rclpy():
    """conftest.py's fixtures load nothing of ROS for a test of the pure core."""
    probe = ('import sys, pytest; code = pytest.main(["-q", "-p", "no:cacheprovider", '
             '"test/test_vec3.py"]); sys.exit(code or (3 if "rclpy" in sys.modules else 0))')
    proc = subprocess.run([sys.executable, '-c', probe], cwd=ROOT, capture_output=True,
                          text=True, timeout=300)
    assert proc.returncode != 3, 'running test/test_vec3.py alone imported rclpy'
    assert proc.returncode == 0, proc.stdout + proc.stderr
