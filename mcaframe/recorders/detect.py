"""Which recording a file is: ``detect_format(path)`` -> ``"mcap"`` or ``"rrd"`` from its magic
bytes (a foreign, empty or missing file is a UserError).  Nothing else is read."""
from __future__ import annotations

import os
import pathlib
import struct

from mcaframe.errors import UserError

MCAP_MAGIC = b"\x89MCAP0\r\n"
RRD_MAGICS = (b"RRF0", b"RRF1", b"RRF2")
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _one_bit_off(a: bytes, b: bytes) -> bool:
    return len(a) == len(b) and sum(bin(x ^ y).count("1") for x, y in zip(a, b)) == 1


def rrd_magic_flipped(path) -> bool:
    """An RRF2 file whose magic has one flipped bit: the first message's header after it says
    so (a store-info message, kind 1, of a plausible length)."""
    try:
        with open(path, "rb") as fh:
            head = fh.read(28)
            size = os.fstat(fh.fileno()).st_size
    except OSError:
        return False
    if len(head) < 28 or not _one_bit_off(head[:4], b"RRF2"):
        return False
    kind, length = struct.unpack_from("<QQ", head, 12)
    return kind == 1 and 0 < length < min(size, 1 << 20)


def detect_format(path) -> str:
    """``"mcap"`` or ``"rrd"`` from the file's magic bytes; UserError otherwise."""
    path = pathlib.Path(path)
    if not path.exists():
        raise UserError("recording not found", file=str(path))
    if not path.is_file():
        raise UserError("not a file", file=str(path))
    try:
        with open(path, "rb") as fh:
            head = fh.read(8)
    except OSError as e:
        raise UserError(f"cannot read the file ({e.strerror})", file=str(path)) from None
    if not head:
        raise UserError("the file is empty, not a recording", file=str(path),
                        allowed="an .mcap or .rrd recording")
    if head.startswith(MCAP_MAGIC[:6]):
        if head != MCAP_MAGIC and len(head) < 8:
            raise UserError("MCAP file cut inside its magic bytes; nothing to read", file=str(path))
        return "mcap"
    if head[:4] in RRD_MAGICS or rrd_magic_flipped(path):
        return "rrd"
    kind = "a PNG image" if head == PNG_MAGIC else "neither MCAP nor Rerun (.rrd) data"
    raise UserError(f"not a recording: the file is {kind}", file=str(path),
                    allowed="an .mcap or .rrd file written by mcaframe (or a foxglove.PointCloud MCAP)")

