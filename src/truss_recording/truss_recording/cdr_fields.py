"""What the recorder reads of a serialized message without decoding it: stamp and step.

The recorded types (``TrussState``, ``ForceCommand``, ``ControllerStatus``; ``/clock``'s
``Clock``) start with a ``builtin_interfaces/Time``; the loop types with a
``std_msgs/Header`` followed by ``uint64 step``. No rclpy here.
"""

import struct

_HEADER_STAMP = struct.Struct('<iI')   # builtin_interfaces/Time right after the CDR header
_UINT32 = struct.Struct('<I')
_UINT64 = struct.Struct('<Q')
_CDR_LE = b'\x00\x01'                  # encapsulation: plain CDR, little endian
REQUEST_OFFSET = 40                    # TrussState.command_requested after step (5 x 8 bytes)


def stamp_ns(data: bytes) -> int:
    """Header stamp of a serialized message whose first field is a Time (all recorded types).

    CDR: 4 bytes encapsulation, then int32 sec and uint32 nanosec, little endian.
    """
    sec, nanosec = _HEADER_STAMP.unpack_from(data, 4)
    return sec * 1_000_000_000 + nanosec


def loop_step(data: bytes):
    """(step, payload offset of step) of a serialized TrussState/ForceCommand/ControllerStatus.

    Each starts with std_msgs/Header (Time, then the frame_id string: uint32 length with the
    terminating NUL, the bytes) and then uint64 ``step``, aligned to 8 from the payload start
    (the 4-byte encapsulation header excluded). None for another encapsulation.
    """
    if data[:2] != _CDR_LE:
        return None
    length = _UINT32.unpack_from(data, 12)[0]
    offset = 4 + ((12 + length + 7) & ~7)
    return _UINT64.unpack_from(data, offset)[0], offset
