"""Docstring conventions over the package, the adapters, tests and benchmarks (ament_pep257's
ignore list, plus D401/D402/D403: our docstrings often start with a paper symbol such as ``e_R``
or a signature-like tuple)."""

import subprocess
import sys

from conftest import ROOT

IGNORE = 'D100,D101,D102,D103,D104,D105,D106,D107,D203,D212,D404,D401,D402,D403'


def test_pep257():
    proc = subprocess.run([sys.executable, '-m', 'pydocstyle', '--convention=pep257',
                           f'--add-ignore={IGNORE}', 'fts_aerial', 'msg_adapters', 'test',
                           'bench'],
                          cwd=ROOT, capture_output=True, text=True)
    assert proc.returncode == 0, 'docstring errors:\n' + proc.stdout + proc.stderr
