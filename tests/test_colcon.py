"""``colcon test`` runs a package's own tests with pytest, and ``colcon test-result`` counts them.

As a ROS user runs them: each package declares pytest as its test runner (``tests_require``
in setup.py, ``<test_depend>python3-pytest</test_depend>``); without that colcon falls back
to unittest, finds nothing and reports success with 0 tests.
"""

import os
import re
import subprocess
from xml.etree import ElementTree

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
COLCON = os.path.join(ROOT, '.venv', 'bin', 'colcon')
# a small package whose tests need no ROS graph, so the check stays fast; every package's
# test/ directory runs the same way
PACKAGE = 'truss_runtime'
SUMMARY = re.compile(r'Summary: (\d+) tests, (\d+) errors, (\d+) failures, (\d+) skipped')


def package_test_modules(package):
    """Name the test modules of ``src/<package>/test`` as pytest does in a JUnit report."""
    folder = os.path.join(ROOT, 'src', package, 'test')
    return {f'{package}.src.{package}.test.{name[:-3]}' for name in os.listdir(folder)
            if name.startswith('test_') and name.endswith('.py')}


def test_colcon_test_runs_the_packages_tests_with_pytest_and_counts_them(tmp_path):
    results = tmp_path / 'test_results'
    run = subprocess.run([COLCON, '--log-base', str(tmp_path / 'log'), 'test',
                          '--base-paths', os.path.join(ROOT, 'src'),
                          '--build-base', os.path.join(ROOT, 'build'),
                          '--install-base', os.path.join(ROOT, 'install'),
                          '--test-result-base', str(results),
                          '--packages-select', PACKAGE,
                          '--event-handlers', 'console_direct-', 'desktop_notification-'],
                         cwd=ROOT, capture_output=True, text=True, timeout=240)
    assert run.returncode == 0, run.stdout + run.stderr
    assert (results / PACKAGE / 'pytest.xml').is_file(), run.stdout
    summary = subprocess.run([COLCON, 'test-result', '--test-result-base', str(results),
                              '--verbose'], capture_output=True, text=True, timeout=60)
    match = SUMMARY.search(summary.stdout)
    assert match, summary.stdout + summary.stderr
    tests, errors, failures, _ = map(int, match.groups())
    cases = ElementTree.parse(results / PACKAGE / 'pytest.xml').getroot().iter('testcase')
    names = [(case.get('classname'), case.get('name')) for case in cases]
    assert (tests, errors, failures) == (len(names), 0, 0), summary.stdout
    assert tests > 0
    assert {module for module, _ in names} == package_test_modules(PACKAGE)   # every module ran
