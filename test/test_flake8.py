"""Code style: flake8 over the package, the adapters, tests and benchmarks (ament_flake8 rules,
99-column lines, see setup.cfg)."""

import subprocess
import sys

from conftest import ROOT


def test_flake8():
    proc = subprocess.run([sys.executable, '-m', 'flake8', 'fts_aerial', 'msg_adapters', 'test',
                           'bench'], cwd=ROOT, capture_output=True, text=True)
    assert proc.returncode == 0, 'flake8 found style errors:\n' + proc.stdout + proc.stderr
