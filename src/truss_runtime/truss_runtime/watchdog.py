"""Input freshness on a steady clock: the pure part of "safe output while the input is stale".

Used by the plant side (commands stale in realtime: safe_force) and by the controller
(states stale: zero force). Times are seconds of a monotonic clock, passed in by the caller.
"""

from typing import Optional


class Watchdog:
    """Tracks whether the newest input is at most ``timeout`` seconds old.

    Before the first input the watchdog counts as expired (nothing to act on). ``lapses``
    counts the transitions fresh -> stale, ``recoveries`` the transitions stale -> fresh
    after a first input, so each outage is counted once however long it lasts.
    """

    def __init__(self, timeout: float):
        if not timeout > 0.0:
            raise ValueError(f'watchdog timeout {timeout!r} must be positive')
        self.timeout = timeout
        self.last_input: Optional[float] = None
        self.stale = True
        self.lapses = 0
        self.recoveries = 0

    def feed(self, now: float) -> bool:
        """Note an input at ``now``; True if it ends an outage (a recovery, not the first)."""
        recovered = self.stale and self.last_input is not None
        self.last_input = now
        self.stale = False
        if recovered:
            self.recoveries += 1
        return recovered

    def expired(self, now: float) -> bool:
        """True while no input came within ``timeout`` (or none yet); counts new lapses."""
        if self.last_input is None:
            return True
        if not self.stale and now - self.last_input > self.timeout:
            self.stale = True
            self.lapses += 1
        return self.stale
