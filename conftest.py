"""The suite's isolation, for every test under the root (``tests/`` and ``src/*/test/``).

The helpers of the ROS tests are in tests/conftest.py.

* a ROS domain of its own: ``ROS_DOMAIN_ID`` is leased for the test from 101..200 by an
  exclusive ``flock`` on ``/tmp/truss-test-domains/<id>.lock``, so that suites running at
  the same time never share a domain, and successive tests of one suite take successive
  domains (a straggler of one test is never a peer in the next). ``TRUSS_TEST_DOMAIN_ID``
  forces one fixed domain for the whole run instead.
* no process outlives it: pytest is a child subreaper (``PR_SET_CHILD_SUBREAPER``), so every
  process a test starts stays its descendant even when its parent dies (a SIGKILLed runner's
  nodes). After each test the leftovers get a grace period to end, then SIGKILL, and the test
  errors naming them.
"""

import errno
import fcntl
import os
import random
import signal
import time
import warnings

import pytest

LEASED_DOMAINS = range(101, 201)   # not 0 (ROS's default) nor 77 (env.sh's)
DOMAIN_LOCK_DIR = '/tmp/truss-test-domains'
STRAY_GRACE_SECONDS = 10.0              # a node stopping on SIGTERM needs well under this
PR_SET_CHILD_SUBREAPER = 36


# ---------------------------------------------------------------- ROS domains
def _fixed_domain():
    """Return the domain TRUSS_TEST_DOMAIN_ID forces, or None."""
    value = os.environ.get('TRUSS_TEST_DOMAIN_ID', '').strip()
    if not value:
        return None
    if not value.isdigit() or not 0 <= int(value) <= 232:
        raise pytest.UsageError(f'TRUSS_TEST_DOMAIN_ID={value!r}: not a ROS domain id 0..232')
    return int(value)


class DomainLeases:
    """Exclusive ROS domains from LEASED_DOMAINS, one flock'd lock file per domain.

    The lock is held on an open file, so a killed suite releases its domains at once. The
    search starts after the last domain leased, from a random point per suite.
    """

    def __init__(self, lock_dir: str = DOMAIN_LOCK_DIR):
        self.lock_dir = lock_dir
        os.makedirs(lock_dir, mode=0o777, exist_ok=True)
        self.next_index = random.randrange(len(LEASED_DOMAINS))

    def lease(self):
        """Return (domain id, open lock file); raise RuntimeError if all are taken."""
        for k in range(len(LEASED_DOMAINS)):
            index = (self.next_index + k) % len(LEASED_DOMAINS)
            domain = LEASED_DOMAINS[index]
            lock = open(os.path.join(self.lock_dir, f'{domain}.lock'), 'a')
            try:
                fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError as e:
                lock.close()
                if e.errno in (errno.EWOULDBLOCK, errno.EACCES):
                    continue
                raise
            self.next_index = index + 1
            return domain, lock
        raise RuntimeError(f'every ROS domain in {LEASED_DOMAINS} is leased by another suite '
                           f'(lock files in {self.lock_dir})')


_leases = None


@pytest.fixture(scope='module', autouse=True)
def _module_ros_domain():
    """Give the module-scoped fixtures a domain of their own (they start before any test)."""
    yield from _ros_domain()


@pytest.fixture(autouse=True)
def _test_ros_domain(_module_ros_domain):
    """Give each test a domain of its own (ROS_DOMAIN_ID of the test and of its children)."""
    yield from _ros_domain()


def _ros_domain():
    global _leases
    fixed = _fixed_domain()
    previous = os.environ.get('ROS_DOMAIN_ID')
    lock = None
    if fixed is not None:
        domain = fixed
    else:
        if _leases is None:
            _leases = DomainLeases()
        domain, lock = _leases.lease()
    os.environ['ROS_DOMAIN_ID'] = str(domain)
    try:
        yield domain
    finally:
        if previous is None:
            os.environ.pop('ROS_DOMAIN_ID', None)
        else:
            os.environ['ROS_DOMAIN_ID'] = previous
        if lock is not None:
            lock.close()                 # releases the flock


# ---------------------------------------------------------------- processes
def pytest_configure(config):
    """Make pytest the subreaper of everything the tests start (Linux prctl)."""
    try:
        import ctypes
        libc = ctypes.CDLL('libc.so.6', use_errno=True)
        if libc.prctl(PR_SET_CHILD_SUBREAPER, 1, 0, 0, 0) != 0:
            raise OSError(ctypes.get_errno(), 'prctl(PR_SET_CHILD_SUBREAPER) failed')
    except (OSError, AttributeError) as e:
        warnings.warn(f'orphaned test processes cannot be collected here: {e}')


def _process_table():
    """Return {pid: (ppid, state, command line)} of every process readable in /proc."""
    table = {}
    for entry in os.listdir('/proc'):
        if not entry.isdigit():
            continue
        try:
            with open(f'/proc/{entry}/stat', encoding='ascii', errors='replace') as f:
                fields = f.read().rsplit(')', 1)[1].split()
            with open(f'/proc/{entry}/cmdline', 'rb') as f:
                cmdline = f.read().replace(b'\0', b' ').decode(errors='replace').strip()
        except OSError:
            continue                       # ended meanwhile
        table[int(entry)] = (int(fields[1]), fields[0], cmdline)
    return table


def descendants(root: int = None):
    """Return {pid: (state, command line)} of all descendants of ``root`` (default: this pid)."""
    root = os.getpid() if root is None else root
    table = _process_table()
    children = {}
    for pid, (ppid, _, _) in table.items():
        children.setdefault(ppid, []).append(pid)
    found, todo = {}, list(children.get(root, []))
    while todo:
        pid = todo.pop()
        found[pid] = table[pid][1:]
        todo.extend(children.get(pid, []))
    return found


def _reap_zombies(found):
    """Collect the exit status of our own ended children (orphans we adopted included)."""
    for pid, (state, _) in found.items():
        if state == 'Z':
            try:
                os.waitpid(pid, os.WNOHANG)
            except ChildProcessError:
                pass


def _live(found):
    return {pid: cmd for pid, (state, cmd) in found.items() if state not in ('Z', 'X')}


def end_stray_processes(keep=(), grace: float = STRAY_GRACE_SECONDS):
    """Wait up to ``grace`` s for our descendants (but ``keep``) to end, SIGKILL the rest.

    Returns {pid: command line} of the ones killed.
    """
    deadline = time.monotonic() + grace
    while True:
        found = descendants()
        _reap_zombies(found)
        live = {pid: cmd for pid, cmd in _live(found).items() if pid not in keep}
        if not live or time.monotonic() >= deadline:
            break
        time.sleep(0.05)
    for pid in live:
        try:
            os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
    kill_deadline = time.monotonic() + 10.0
    while set(_live(descendants())) & set(live) and time.monotonic() < kill_deadline:
        _reap_zombies(descendants())
        time.sleep(0.05)
    _reap_zombies(descendants())
    return live


# helper processes Python's multiprocessing starts for the pytest process itself the first
# time a test uses it (a Dask LocalCluster, a process pool), meant to live as long as it does
INTERPRETER_HELPERS = ('from multiprocessing.resource_tracker import main',
                       'from multiprocessing.forkserver import main')


def _interpreter_helpers():
    """Return the pids of this process's own multiprocessing helpers (INTERPRETER_HELPERS)."""
    table = _process_table()
    return {pid for pid, (ppid, _, cmd) in table.items()
            if ppid == os.getpid() and any(h in cmd for h in INTERPRETER_HELPERS)}


@pytest.fixture(autouse=True)
def _no_stray_processes(_test_ros_domain):
    """Make sure every process the test started is gone before the next test starts.

    Processes already running before it (of a module-scoped fixture) are left alone.
    """
    before = set(_live(descendants()))
    yield
    left = end_stray_processes(keep=before | _interpreter_helpers())
    assert not left, ('processes the test left running (SIGKILLed after '
                      f'{STRAY_GRACE_SECONDS} s): ' + '; '.join(
                          f'{pid}: {cmd[:200]}' for pid, cmd in left.items()))
