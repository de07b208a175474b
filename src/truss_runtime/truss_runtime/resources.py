"""What a computation may ask of the machine: memory, checked before it starts (no rclpy).

A run whose arrays cannot fit in this machine's physical memory is refused up front with the
size it would need (:func:`check_memory`), instead of dying in the allocation with a
MemoryError (or swapping for hours) after it started.
"""

import os


class TooLarge(ValueError):
    """A computation that needs more memory than the machine has; the message says how much."""


def physical_memory() -> int:
    """Return the machine's physical memory in bytes (``os.sysconf``)."""
    return os.sysconf('SC_PAGE_SIZE') * os.sysconf('SC_PHYS_PAGES')


def format_bytes(size: float) -> str:
    """Return ``size`` bytes in binary units, three significant digits: ``'14.6 TiB'``."""
    for unit in ('B', 'KiB', 'MiB', 'GiB', 'TiB', 'PiB'):
        if size < 1024 or unit == 'PiB':
            return f'{size:.3g} {unit}'
        size /= 1024


def check_memory(size: float, what: str) -> None:
    """Refuse a computation whose arrays need more than the physical memory.

    Parameters
    ----------
    size : float
        Bytes the computation would allocate at once.
    what : str
        What needs them, for the message (e.g. ``'the trajectory of 2e+12 plant steps'``).

    Raises
    ------
    TooLarge
        A ValueError naming ``what``, the size needed and the memory of the machine.
    """
    have = physical_memory()
    if size > have:
        raise TooLarge(f'{what} needs {format_bytes(size)} of memory; this machine has '
                       f'{format_bytes(have)}: ask for fewer periods (or steps)')
