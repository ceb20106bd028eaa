"""The messages of a Rerun (.rrd) file, each framed and decoded on its own, so that damage
loses only the messages it hits (the reader of :mod:`mcaframe.recorders.rrd_reader` builds
frames from them).

The RRF2 stream is a 12-byte header, then ``{kind u64, len u64, payload}`` messages; an
ArrowMsg's Arrow IPC payload is decoded and fully validated by pyarrow, in Python, before any
of it reaches Rerun's decoder (which can abort the process on damaged bytes).  Older
encodings go through Rerun's own reader.  Nothing read is executed.
"""
from __future__ import annotations

import mmap
import os
import pathlib
import struct
import tempfile
import warnings

from mcaframe.errors import UserError
from mcaframe.recorders.detect import rrd_magic_flipped

def _salvage_rrd(path: pathlib.Path, out: pathlib.Path) -> int:
    """Copy the complete messages of a torn .rrd (header + {kind u64, len u64, payload}*) to
    ``out``; returns the number of messages kept."""
    data = path.read_bytes()
    if len(data) < 12:
        raise ValueError("shorter than the RRD stream header")
    off, n = 12, 0
    while off + 16 <= len(data):
        kind, length = struct.unpack_from("<QQ", data, off)
        if kind == 0 or off + 16 + length > len(data):
            break
        off += 16 + length
        n += 1
    out.write_bytes(data[:off])
    return n


_RRD_KINDS = (1, 2, 3)     # SetStoreInfo, ArrowMsg, BlueprintActivationCommand; 0 ends the stream
_RRD_TRAILER = 64          # bytes after the end-of-stream message's payload (Rerun writes 32)


def _rrd_framing(data: bytes):
    """Walk the message framing of an .rrd (12-byte header, then {kind u64, len u64, payload}*,
    a kind-0 message ends the stream) without trusting it: returns (messages as (offset, kind,
    length), damaged stretches as (offset, bytes), ended).  A header whose kind or length is
    damaged is skipped to the next offset where two headers chain (or the end marker follows);
    a last message cut short with nothing readable after it is a torn tail (``ended`` False),
    not damage."""
    n = len(data)

    def is_end(p, length) -> bool:
        """An end-of-stream message: its payload (the footer) reaches to the end of the file,
        but for a short trailer."""
        return p + 16 + length <= n and n - (p + 16 + length) <= _RRD_TRAILER

    def head(p):
        if p + 16 > n:
            return None
        return struct.unpack_from("<QQ", data, p)

    def chains(p, hops=2) -> bool:
        """A valid header at p whose successor is valid too (or the end of the data)."""
        for _ in range(hops):
            if p == n:
                return True
            h = head(p)
            if h is None:
                return False
            k, length = h
            if k == 0:
                return is_end(p, length)
            if k not in _RRD_KINDS or p + 16 + length > n:
                return False
            p += 16 + length
        return True

    def resync(p):
        """The next offset >= p where a chain of headers starts, or None."""
        pats = [struct.pack("<Q", k) for k in (0,) + _RRD_KINDS]
        while True:
            cands = [q for q in (data.find(pt, p) for pt in pats) if q >= 0]
            if not cands:
                return None
            q = min(cands)
            if chains(q):
                return q
            p = q + 1

    def skip_ok(p) -> bool:
        """The header at p has a damaged kind but a length that lands on a valid header."""
        h = head(p)
        return h is not None and h[1] > 0 and chains(p + 16 + h[1], 1)

    msgs, damaged = [], []
    off = 12
    ended = False
    while off + 16 <= n:
        k, length = head(off)
        nxt = off + 16 + length
        if k == 0 and is_end(off, length):
            ended = True
            break
        if k in _RRD_KINDS and nxt <= n:
            if chains(nxt, 1) or skip_ok(nxt):
                msgs.append((off, k, length))
                off = nxt
                continue
            q = resync(off + 16)
            if q is None or nxt <= q:
                # this header is plausible and the one after it is damaged (or torn): keep this
                # message (its payload is checked when it is decoded)
                msgs.append((off, k, length))
                if q is not None and nxt < q:
                    damaged.append((nxt, q - nxt))
                off = nxt if q is None else q
            else:
                damaged.append((off, q - off))           # this length overshoots a valid header
                off = q
            continue
        if k not in _RRD_KINDS and 0 < length and nxt <= n and chains(nxt, 1):
            damaged.append((off, 16 + length))          # damaged kind, intact length
            off = nxt
            continue
        q = resync(off + 1)
        if q is None:
            if not (k in _RRD_KINDS and nxt > n):
                damaged.append((off, n - off))
            break                                        # else: a torn last message
        damaged.append((off, q - off))
        off = q
    return msgs, damaged, ended


def _rrd_stream(p):
    import rerun.chunk as rc
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        chunks = list(rc.RrdReader(str(p)).stream())
    no_footer = any("footer" in str(w.message).lower() for w in caught)
    return chunks, no_footer


def _reraise_interrupt(e: BaseException) -> None:
    """Let Ctrl-C and exit through; anything else a decoder raises on damaged bytes is a damaged
    message."""
    if isinstance(e, (KeyboardInterrupt, SystemExit, GeneratorExit, MemoryError)):
        raise e


class RrdChunk:
    """What the frame reader takes from a Rerun chunk (``rerun.chunk`` gives the same)."""

    __slots__ = ("entity_path", "is_static", "_rb")

    def __init__(self, entity_path: str, is_static: bool, rb):
        self.entity_path, self.is_static, self._rb = entity_path, is_static, rb

    def to_record_batch(self):
        return self._rb


def _pb_fields(b: bytes) -> dict:
    """The top-level fields of a protobuf message (field number -> int or bytes); strict: any
    inconsistency raises ValueError."""
    def varint(i):
        r = sh = 0
        while True:
            if i >= len(b) or sh > 63:
                raise ValueError("bad varint")
            c = b[i]
            i += 1
            r |= (c & 0x7F) << sh
            sh += 7
            if not c & 0x80:
                return r, i
    out, i = {}, 0
    while i < len(b):
        key, i = varint(i)
        f, wt = key >> 3, key & 7
        if wt == 0:
            v, i = varint(i)
        elif wt == 2:
            n, i = varint(i)
            if i + n > len(b):
                raise ValueError("field runs past the message")
            v, i = b[i:i + n], i + n
        elif wt in (1, 5):
            n = 8 if wt == 1 else 4
            if i + n > len(b):
                raise ValueError("field runs past the message")
            v, i = b[i:i + n], i + n
        else:
            raise ValueError(f"wire type {wt}")
        out[f] = v
    return out


def rrd_arrow_msg(payload: bytes) -> RrdChunk:
    """Decode one ArrowMsg (protobuf: 2 compression, 3 uncompressed size, 4 encoding, 5 Arrow IPC
    payload) with pyarrow, fully validated: damaged bytes raise here, in Python, instead of
    reaching Rerun's decoder (which can abort the process on them)."""
    import lz4.block
    import pyarrow as pa

    fs = _pb_fields(payload)
    body, comp, size, enc = fs.get(5), fs.get(2, 1), fs.get(3), fs.get(4, 1)
    if not isinstance(body, bytes) or enc != 1:
        raise ValueError("not an Arrow IPC message")
    if comp == 2:
        if not isinstance(size, int) or size > 64 * len(body) + 4096:
            raise ValueError("implausible uncompressed size")
        raw = lz4.block.decompress(body, uncompressed_size=size)
        if len(raw) != size:
            raise ValueError("uncompressed size differs")
    elif comp == 1:
        raw = body
    else:
        raise ValueError(f"unknown compression {comp}")
    batches = list(pa.ipc.open_stream(raw))
    if not batches:
        raise ValueError("no record batch")
    rb = (batches[0] if len(batches) == 1
          else pa.Table.from_batches(batches).combine_chunks().to_batches()[0])
    rb.validate(full=True)            # offsets, lengths, UTF-8 of the strings
    names = rb.schema.names           # (field names must decode too)
    meta = rb.schema.metadata or {}
    path = meta.get(b"rerun:entity_path")
    if path is None or not names:
        raise ValueError("no entity path")
    static = not any((f.metadata or {}).get(b"rerun:kind") == b"index" for f in rb.schema)
    return RrdChunk(path.decode("utf-8"), static, rb)


def _rrd_chunks_legacy(rec):
    """Older RRD encodings: Rerun's own reader (a torn tail is cut at the last whole message)."""
    try:
        chunks, no_footer = _rrd_stream(rec.path)
        return chunks, not no_footer
    except (RuntimeError, ValueError, OSError) as first:
        with tempfile.TemporaryDirectory() as tmp:
            fixed = pathlib.Path(tmp) / "salvaged.rrd"
            try:
                kept = _salvage_rrd(rec.path, fixed)
                if kept == 0:
                    raise ValueError("no complete message")
                chunks, _ = _rrd_stream(fixed)
            except (RuntimeError, ValueError, OSError) as e:
                raise UserError(f"damaged Rerun file, cannot read it ({first}; salvage: {e})",
                                file=str(rec.path)) from None
        return chunks, False


def rrd_chunks(rec):
    """(chunks, complete): the chunk of every intact message, in file order.  Each message is
    framed and decoded on its own, so damage loses only the messages it hits; the damaged
    stretches go to ``rec.damaged_chunks``.  A torn tail makes ``complete`` False."""
    rec.damaged_chunks = []
    try:
        import lz4.block  # noqa: F401
    except ImportError:
        return _rrd_chunks_legacy(rec)
    with open(rec.path, "rb") as fh:
        magic = fh.read(4)
        if os.fstat(fh.fileno()).st_size < 12 or (magic != b"RRF2"
                                                  and not rrd_magic_flipped(rec.path)):
            return _rrd_chunks_legacy(rec)
        with mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ) as data:
            msgs, damaged, ended = _rrd_framing(data)
            if magic != b"RRF2":
                damaged.append((0, 4))     # a flipped bit in the magic: the messages are fine
            chunks = []
            for off, kind, length in msgs:
                if kind != 2:
                    continue               # store info and blueprint commands: not needed
                try:
                    chunks.append(rrd_arrow_msg(data[off + 16:off + 16 + length]))
                except BaseException as e:  # noqa: BLE001 -- anything the bytes make the decoders raise
                    _reraise_interrupt(e)
                    damaged.append((off, 16 + length))
    if not chunks and not damaged and msgs:
        return _rrd_chunks_legacy(rec)     # an encoding this reader does not know
    rec.damaged_chunks = [{"offset": o, "bytes": nb, "steps": None} for o, nb in sorted(damaged)]
    return chunks, ended

