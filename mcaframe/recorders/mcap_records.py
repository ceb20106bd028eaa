"""The records of an MCAP file, read so that damage loses only what it hits (the reader of
:mod:`mcaframe.recorders.mcap_reader` builds frames from them).

Chunks are broken up into their records with their CRCs checked.  A chunk that fails its CRC
or does not decode is skipped; where the record framing itself is damaged, reading goes on at
the next chunk that passes its CRC or that the summary's chunk index names.  A torn tail (a
file cut inside a record: a run killed with ``kill -9``) just ends the stream.  The ``mcap``
library parses each record; nothing read is executed.
"""
from __future__ import annotations

import struct
from typing import Any, Iterator

from mcaframe.errors import UserError
from mcaframe.recorders.detect import MCAP_MAGIC

_MCAP_OPCODES = frozenset(range(0x01, 0x10))   # Header .. DataEnd
_CHUNK_MIN_BODY = 40     # a chunk's fixed fields: 3 x u64 times/size, u32 CRC, two lengths


class LostChunk:
    """Yielded by :func:`mcap_records` where a damaged stretch of the file was skipped."""


def _mcap_parse(buf: bytes):
    """One top-level MCAP record (header included) parsed by the ``mcap`` library; chunks are
    returned whole."""
    import io

    from mcap.stream_reader import StreamReader

    return next(StreamReader(io.BytesIO(buf), skip_magic=True, emit_chunks=True).records)


def _mcap_chunk_records(buf: bytes):
    """The records of the chunk record ``buf``, its CRC checked (raises when it fails)."""
    from mcap.records import Chunk
    from mcap.stream_reader import breakup_chunk

    chunk = _mcap_parse(buf)
    if not isinstance(chunk, Chunk):
        raise ValueError("not a chunk")
    return chunk, breakup_chunk(chunk, validate_crc=True)


def _mcap_next_chunk(mm, start: int, size: int) -> int | None:
    """Offset of the first chunk at or after ``start`` that parses and passes its CRC (a
    resynchronisation point after damaged framing), or None."""
    c = start
    while True:
        c = mm.find(b"\x06", c, size - 9)
        if c < 0:
            return None
        length = struct.unpack_from("<Q", mm, c + 1)[0]
        if _CHUNK_MIN_BODY <= length <= size - c - 9:
            try:
                chunk, _ = _mcap_chunk_records(mm[c:c + 9 + length])
                if chunk.uncompressed_crc != 0:
                    return c
            except KeyboardInterrupt:
                raise
            except Exception:         # noqa: BLE001 -- not a chunk: keep looking
                pass
        c += 1


def _mcap_summary(fh):
    """The file's summary section (chunk index, repeated schemas and channels, statistics) when
    the footer and summary read, else None (a cut file has none)."""
    from mcap.reader import make_reader

    try:
        return make_reader(fh).get_summary()
    except KeyboardInterrupt:
        raise
    except Exception:                     # noqa: BLE001 -- no usable summary
        return None


_DATA_END = bytes([0x0F]) + (4).to_bytes(8, "little")    # a DataEnd record's opcode and length


def mcap_records(rec, fh, size: int) -> Iterator[Any]:
    """The MCAP records of the file in order, chunks broken up into their records with their CRCs
    checked.  Damage does not end the reading: a chunk that fails its CRC or does not decode is
    skipped and reading goes on at the record after it; where the record framing itself is
    damaged (an opcode or a length, also one that turns a chunk into another valid record, which
    the summary's chunk index shows when the file has one), at the next chunk that passes its
    CRC or that the index names.  Each skipped stretch is listed in ``rec.damaged_chunks`` (byte
    offset where it starts, its length, the steps it held when its header or the index says) and
    marked by a :class:`LostChunk` in the stream; ``rec.record_offset`` is the offset of the
    record being yielded.  Sets ``rec.complete`` at the data end, ``rec.summary_damaged`` when
    the summary after it does not read to the footer; a file that ends inside a record (a torn
    tail) just ends."""
    import mmap

    from mcap.records import Chunk, DataEnd, Footer

    if size < len(MCAP_MAGIC):
        rec.read_error = EOFError("file shorter than the MCAP magic")
        return
    try:
        mm = mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ)
    except (OSError, ValueError) as e:
        raise UserError(f"cannot map the file for reading ({e})", file=str(rec.path)) from None
    rec.mcap_summary = summ = _mcap_summary(fh)
    # chunk offset -> (record length, first and last log time)
    index = {} if summ is None else {
        int(ci.chunk_start_offset): (int(ci.chunk_length), int(ci.message_start_time),
                                     int(ci.message_end_time)) for ci in summ.chunk_indexes}
    starts = sorted(index)

    def resync(after: int) -> int | None:
        """Where reading goes on after damage at ``after``: the next chunk that passes its CRC
        or that the index names, else (when the file has an intact summary) the data end."""
        cands = [c for c in (_mcap_next_chunk(mm, after + 1, size),
                             next((o for o in starts if o > after), None)) if c is not None]
        if cands:
            return min(cands)
        if index:
            k = mm.find(_DATA_END, after + 1)
            return k if k >= 0 else None
        return None

    def lose(at: int, nxt: int, steps=None):
        if steps is None and at in index:
            steps = index[at][1:]
        rec.damaged_chunks.append({"offset": at, "bytes": nxt - at, "steps": steps})

    try:
        if mm[:len(MCAP_MAGIC)] != MCAP_MAGIC:
            rec.read_error = ValueError("no MCAP magic at the start")
            return
        pos = len(MCAP_MAGIC)
        in_summary = False
        while pos < size:
            if pos + 9 > size:
                rec.read_error = EOFError(f"the file ends inside a record header at byte {pos}")
                break                                  # torn tail
            opcode, length = struct.unpack_from("<BQ", mm, pos)
            end = pos + 9 + length
            framing_ok = (opcode in _MCAP_OPCODES and end <= size
                          and (pos not in index or (opcode == 0x06 and end - pos == index[pos][0]))
                          and (opcode != 0x0F or length == 4)
                          and (opcode != 0x02 or (in_summary and length == 20)))
            if not framing_ok:
                if in_summary:
                    break
                nxt = resync(pos)
                if nxt is None:
                    if opcode not in _MCAP_OPCODES:    # not a torn tail: damage near the end
                        rec.damaged_at = pos
                        rec.read_error = ValueError(f"invalid MCAP opcode {opcode:#x} at byte {pos}")
                    else:                              # torn tail
                        rec.read_error = EOFError(f"the file ends inside the record at byte {pos}")
                    break
                lose(pos, nxt)
                yield LostChunk()
                pos = nxt
                continue
            buf = mm[pos:end]
            try:
                if opcode == 0x06:
                    _, records = _mcap_chunk_records(buf)
                else:
                    records = [_mcap_parse(buf)]
            except KeyboardInterrupt:
                raise
            except Exception:   # noqa: BLE001 -- a damaged record: skip it, go on after it
                if in_summary:
                    break
                steps = None
                if opcode == 0x06 and pos not in index:
                    try:
                        ch = _mcap_parse(buf)
                        steps = (int(ch.message_start_time), int(ch.message_end_time))
                    except Exception:   # noqa: BLE001 -- its header is damaged too
                        pass
                lose(pos, end, steps)
                yield LostChunk()
                pos = end
                continue
            rec.record_offset = pos
            pos = end
            for r in records:
                if isinstance(r, DataEnd):
                    rec.complete = True       # all data is here; the summary section follows
                    in_summary = True
                elif isinstance(r, Footer):
                    if mm[pos:pos + len(MCAP_MAGIC)] != MCAP_MAGIC:
                        rec.summary_damaged = True     # the closing magic is cut or damaged
                    return
                elif not isinstance(r, Chunk):
                    yield r
        if in_summary:
            rec.summary_damaged = True    # the data is complete; only the index is damaged
        elif rec.read_error is None:
            rec.read_error = EOFError(f"the file ends at byte {size} before its data end")
    finally:
        mm.close()

