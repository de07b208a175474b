"""A disk that fills up or fails, for the recorder's writer (tests without root).

:class:`FaultyOs` stands in for the ``os`` module of ``truss_recording.part_writer`` (a test
sets it with ``monkeypatch.setattr(part_writer, 'os', FaultyOs(...))``); every other call
goes to the real ``os``. The file being written holds at most ``capacity`` bytes: the write
that crosses it writes what fits and returns that count, as the kernel does at a full disk
(ENOSPC) or a file size limit (EFBIG), and the next write raises ``OSError(error)``. A write
at an offset (``pwrite``, how the writer ends a file) has the same room, so the room a cut
frees can be used; with ``broken`` (EIO: the device itself fails) every write from the first
error on fails.
"""

import os


class FaultyOs:
    """The ``os`` module with writes that fail at ``capacity`` bytes (see the module)."""

    def __init__(self, capacity: int, error: int, broken: bool = False):
        self.capacity = capacity
        self.error = error
        self.broken = broken
        self.failed = False

    def __getattr__(self, name):
        return getattr(os, name)

    def _fail(self):
        self.failed = True
        raise OSError(self.error, os.strerror(self.error))

    def write(self, fd: int, data) -> int:
        """Write what fits below ``capacity`` at the file's position."""
        return self.pwrite(fd, data, os.lseek(fd, 0, os.SEEK_CUR), advance=True)

    def pwrite(self, fd: int, data, offset: int, advance: bool = False) -> int:
        """Write what fits below ``capacity`` at ``offset``."""
        room = self.capacity - offset
        if room <= 0 or (self.broken and self.failed):
            self._fail()
        n = os.pwrite(fd, bytes(data[:room]), offset)
        if advance:
            os.lseek(fd, n, os.SEEK_CUR)
        return n
