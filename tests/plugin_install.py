"""Install a control-law plugin package into a directory of its own, offline, for the tests.

    install_plugin('examples/truss_law_example', TARGET)   # then TARGET on PYTHONPATH

The project is installed with ``pip install --no-deps --no-index --target TARGET``, never
into the venv and without network. pip builds a wheel with the environment's own setuptools
(``--no-build-isolation``) when that setuptools can build wheels (setuptools >= 70.1, or with
the ``wheel`` package). The venv's setuptools 65 cannot (``invalid command 'bdist_wheel'``):
then :func:`build_wheel` builds the wheel here, the metadata written by that setuptools
(``egg_info``: the project's name, version and entry points, read from its pyproject.toml),
the files zipped as a wheel, and pip installs that wheel (installing a wheel needs no
``wheel`` package). Either way pip writes the ``.dist-info`` with ``entry_points.txt`` that
``importlib.metadata`` reads. For pure-Python projects in flat layout, as the plugins here.
"""

import base64
import hashlib
import importlib.util
from pathlib import Path
import re
import shutil
import subprocess
import sys
import zipfile

PIP = [sys.executable, '-m', 'pip', 'install', '--no-deps', '--no-index',
       '--disable-pip-version-check', '--no-warn-script-location', '--quiet']


def setuptools_builds_wheels() -> bool:
    """Return whether pip can build a wheel here without build isolation.

    True with setuptools' own bdist_wheel (setuptools >= 70.1) or the ``wheel`` package.
    """
    return (importlib.util.find_spec('wheel') is not None
            or importlib.util.find_spec('setuptools.command.bdist_wheel') is not None)


def _record_line(path: str, data: bytes) -> str:
    digest = base64.urlsafe_b64encode(hashlib.sha256(data).digest()).rstrip(b'=').decode()
    return f'{path},sha256={digest},{len(data)}'


def copy_project(project: Path, work: Path) -> Path:
    """Copy ``project`` to ``work``/source (a build writes build/ and *.egg-info into it)."""
    source = work / 'source'
    shutil.copytree(project, source, ignore=shutil.ignore_patterns(
        'build', '*.egg-info', '__pycache__'))
    return source


def build_wheel(source: Path, work: Path) -> Path:
    """Build a pure-Python wheel of the project in ``source`` with setuptools' metadata only.

    Parameters
    ----------
    source : Path
        The project directory (pyproject.toml or setup.py, flat layout), a scratch copy.
    work : Path
        A scratch directory for the metadata and the wheel.

    Returns
    -------
    Path
        The wheel file ``NAME-VERSION-py3-none-any.whl``.
    """
    meta = work / 'metadata'
    meta.mkdir()
    subprocess.run([sys.executable, '-c', 'from setuptools import setup; setup()',
                    'egg_info', '--egg-base', str(meta)], cwd=source, check=True,
                   capture_output=True, text=True)
    (egg_info,) = meta.glob('*.egg-info')
    pkg_info = (egg_info / 'PKG-INFO').read_text(encoding='utf-8')
    name = re.search(r'^Name: (.+)$', pkg_info, re.M).group(1).strip()
    version = re.search(r'^Version: (.+)$', pkg_info, re.M).group(1).strip()
    stem = f"{re.sub(r'[-_.]+', '_', name)}-{version}"
    top = (egg_info / 'top_level.txt').read_text(encoding='utf-8').split()
    files = {}
    for rel in (egg_info / 'SOURCES.txt').read_text(encoding='utf-8').split():
        if rel.endswith('.py') and rel.split('/')[0].removesuffix('.py') in top:
            files[rel] = (source / rel).read_bytes()
    dist = f'{stem}.dist-info'
    files[f'{dist}/METADATA'] = pkg_info.encode()
    files[f'{dist}/WHEEL'] = (b'Wheel-Version: 1.0\nGenerator: tests/plugin_install.py\n'
                              b'Root-Is-Purelib: true\nTag: py3-none-any\n')
    for extra in ('entry_points.txt', 'top_level.txt'):
        if (egg_info / extra).exists():
            files[f'{dist}/{extra}'] = (egg_info / extra).read_bytes()
    record = [_record_line(path, data) for path, data in files.items()] + [f'{dist}/RECORD,,']
    files[f'{dist}/RECORD'] = ('\n'.join(record) + '\n').encode()
    wheel = work / f'{stem}-py3-none-any.whl'
    with zipfile.ZipFile(wheel, 'w', zipfile.ZIP_DEFLATED) as z:
        for path, data in files.items():
            z.writestr(path, data)
    return wheel


def install_plugin(project, target, work=None) -> Path:
    """Install ``project`` into ``target`` with pip, offline, without touching the venv.

    Parameters
    ----------
    project : str or Path
        The plugin's project directory.
    target : str or Path
        The directory to install into (put it on PYTHONPATH to use the plugin).
    work : str or Path, optional
        Scratch directory for the copy of the project and the build (default: ``target``
        + ``.build``); nothing is written into ``project``.

    Returns
    -------
    Path
        ``target``.

    Raises
    ------
    subprocess.CalledProcessError
        If setuptools or pip fail (their output in the exception).
    """
    target = Path(target)
    work = Path(work) if work is not None else target.with_name(target.name + '.build')
    work.mkdir(parents=True, exist_ok=True)
    source = copy_project(Path(project), work)
    if setuptools_builds_wheels():
        what = ['--no-build-isolation', str(source)]
    else:
        what = [str(build_wheel(source, work))]
    subprocess.run(PIP + ['--target', str(target)] + what, check=True, capture_output=True,
                   text=True)
    return target
