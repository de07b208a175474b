"""The linters, run as tests: ruff with the project's ruff.toml finds nothing.

As ros2/demos runs ament_flake8 and ament_pep257 among its packages' tests: ``ruff check``
(PEP 8 at 99 columns, import order, pyflakes, numpy-convention docstrings) over src/, tests/,
scripts/, examples/ and the root conftest.py, and a file with known violations to show the
check fails.
"""

import os
import re
import subprocess
import sys

from conftest import ROOT

CONFIG = os.path.join(ROOT, 'ruff.toml')
CHECKED = ('src', 'tests', 'scripts', 'examples', 'conftest.py')


def _ruff() -> list:
    """Return the command that runs ruff: the venv's own executable, else ``python -m ruff``."""
    executable = os.path.join(os.path.dirname(sys.executable), 'ruff')
    if os.access(executable, os.X_OK):
        return [executable]
    return [sys.executable, '-m', 'ruff']


def _ruff_check(*paths) -> subprocess.CompletedProcess:
    """Run ``ruff check`` with the project's config over ``paths``, from the root.

    No cache is written into the checkout; one finding per line (``path:row:col: CODE ...``).
    """
    return subprocess.run([*_ruff(), 'check', '--no-cache', '--config', CONFIG,
                           '--output-format', 'concise', *paths],
                          cwd=ROOT, capture_output=True, text=True, timeout=120)


def test_ruff_finds_nothing():
    result = _ruff_check(*CHECKED)
    print(result.stdout, result.stderr, sep='\n')
    assert result.returncode == 0, f'ruff check {" ".join(CHECKED)}:\n' \
        f'{result.stdout}{result.stderr}'


def test_ruff_reports_a_file_that_breaks_the_rules(tmp_path):
    """Check that the same command fails on an unused import and an unfinished summary.

    The rules come from ruff.toml: ruff's defaults would not report the docstring.
    """
    bad = tmp_path / 'bad_module.py'
    bad.write_text('"""A summary without its period"""\n\nimport os\n')
    result = _ruff_check(str(bad))
    print(result.stdout, result.stderr, sep='\n')
    codes = set(re.findall(r'^\S*bad_module\.py:\d+:\d+: ([A-Z]+[0-9]+) ', result.stdout,
                           re.MULTILINE))
    assert result.returncode == 1, result.stdout + result.stderr
    assert 'F401' in codes and codes & {'D400', 'D415'}, codes
