"""Where a run's code came from: the git revision of the checkout."""

import os
import subprocess
from typing import Optional


def git_revision(root: Optional[str] = None) -> str:
    """Return the project's git revision, or 'unknown' outside a checkout.

    Parameters
    ----------
    root : str, optional
        The checkout to ask. Without it: ``$TRUSS_FUZZY_FL_ROOT`` (set by scripts/env.sh),
        else where this module's source lives (a symlink install points into the checkout),
        else the working directory, the first that answers.

    Returns
    -------
    str
        ``git describe --always --dirty --abbrev=12`` ('-dirty' for uncommitted changes), or
        'unknown'.
    """
    candidates = [root] if root else [os.environ.get('TRUSS_FUZZY_FL_ROOT'),
                                      os.path.dirname(os.path.realpath(__file__)),
                                      os.getcwd()]
    for directory in filter(None, candidates):
        try:
            rev = subprocess.run(['git', '-C', directory, 'describe', '--always', '--dirty',
                                  '--abbrev=12'], capture_output=True, text=True, timeout=10)
        except (OSError, subprocess.TimeoutExpired):
            continue
        if rev.returncode == 0 and rev.stdout.strip():
            return rev.stdout.strip()
    return 'unknown'
