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

    Parameters
    ----------
    timeout : float
        Seconds an input stays fresh; positive (ValueError otherwise).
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
        """Note an input at ``now`` and return whether it ends an outage.

        Parameters
        ----------
        now : float
            Seconds of the caller's monotonic clock.

        Returns
        -------
        bool
            True for a recovery (an input after a lapse; not the first input).
        """
        recovered = self.stale and self.last_input is not None
        self.last_input = now
        self.stale = False
        if recovered:
            self.recoveries += 1
        return recovered

    def expired(self, now: float) -> bool:
        """Return whether the input is stale at ``now``, counting a new lapse.

        Parameters
        ----------
        now : float
            Seconds of the caller's monotonic clock.

        Returns
        -------
        bool
            True while no input came within ``timeout`` seconds before ``now`` (or none yet).
        """
        if self.last_input is None:
            return True
        if not self.stale and now - self.last_input > self.timeout:
            self.stale = True
            self.lapses += 1
        return self.stale
