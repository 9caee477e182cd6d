"""The embedded bus's wire format between a node and the server, over one TCP connection.

Written by hand because nothing off the shelf carries CAN frames with the two
stamps the measurements need (when the node sent a frame, when it won the bus)
and no more: a fixed 32-byte record per frame, both ways, after a short hello
from the server. Classic CAN only (8 data bytes at most).
"""

from __future__ import annotations

import struct

MAGIC = b"ACCBUS"
VERSION = 1
HELLO = struct.Struct("<6sHIH")     # magic, version, bitrate (bit/s), transmit queue depth (frames)
RECORD = struct.Struct("<ddIB8s3x")  # sent (epoch s), on the bus (epoch s, 0 from a node), id|flags, dlc, data
FLAG_EXTENDED = 0x8000_0000
FLAG_REMOTE = 0x4000_0000
ID_MASK = 0x1FFF_FFFF


def pack_id(arbitration_id: int, extended: bool, remote: bool) -> int:
    return (arbitration_id & ID_MASK) | (FLAG_EXTENDED if extended else 0) | (FLAG_REMOTE if remote else 0)


def unpack_id(word: int) -> tuple[int, bool, bool]:
    """(arbitration id, extended, remote)"""
    return word & ID_MASK, bool(word & FLAG_EXTENDED), bool(word & FLAG_REMOTE)
