"""Install a control-law plugin package into a directory of its own, offline, for the tests.

    install_plugin('examples/truss_law_example', TARGET)   # then TARGET on PYTHONPATH

``pip install --no-deps --no-build-isolation --no-index --target TARGET``: never into the
venv, without network, built by the venv's own setuptools and ``wheel``
(requirements.txt). pip writes the ``.dist-info`` with the ``entry_points.txt`` that
``importlib.metadata`` reads. The project is copied first: pip's in-tree build writes
``build/`` and ``*.egg-info`` into the project directory.
"""

from pathlib import Path
import shutil
import subprocess
import sys

PIP = [sys.executable, '-m', 'pip', 'install', '--no-deps', '--no-build-isolation',
       '--no-index', '--disable-pip-version-check', '--no-warn-script-location', '--quiet']


def install_plugin(project, target, work=None) -> Path:
    """Install ``project`` into ``target`` with pip, offline, without touching the venv.

    Parameters
    ----------
    project : str or Path
        The plugin's project directory.
    target : str or Path
        The directory to install into (put it on PYTHONPATH to use the plugin).
    work : str or Path, optional
        Scratch directory for the copy of the project (default: ``target`` + ``.build``);
        nothing is written into ``project``.

    Returns
    -------
    Path
        ``target``.

    Raises
    ------
    subprocess.CalledProcessError
        If pip fails (its output in the exception).
    """
    target = Path(target)
    work = Path(work) if work is not None else target.with_name(target.name + '.build')
    source = work / 'source'
    shutil.copytree(project, source, dirs_exist_ok=True, ignore=shutil.ignore_patterns(
        'build', '*.egg-info', '__pycache__'))
    subprocess.run(PIP + ['--target', str(target), str(source)], check=True,
                   capture_output=True, text=True)
    return target
