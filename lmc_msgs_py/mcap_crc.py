"""CRC32 checksums of MCAP files: write them into a finished file, and check a file against them.

MCAP keeps three CRC32 fields (0 means "not computed"; the format's specification, "Chunk", "Data End" and
"Footer" records):

- each Chunk record's ``uncompressed_crc``: over the chunk's records after decompression;
- the Data End record's ``data_section_crc``: over every byte from the file's start up to the Data End
  record;
- the Footer's ``summary_crc``: over the summary section up to and including the footer's
  ``summary_offset_start`` field.

The ``rosbags`` writer leaves all three at 0, so a flipped bit in a message went unnoticed.
:func:`add_crcs` fills them in place once a bag is closed (the lengths do not change);
:func:`check_mcap` reports every record that fails its checksum or its framing, with the byte offset and
the topics of the messages it holds. Both are pure Python (``zlib.crc32``; zstd from the standard library's
``compression.zstd`` or its backport), no rclpy.
"""
from __future__ import annotations

import struct
import zlib
from dataclasses import dataclass, field
from pathlib import Path

MAGIC = b"\x89MCAP0\r\n"
OP_FOOTER, OP_CHANNEL, OP_CHUNK, OP_MESSAGE_INDEX, OP_DATA_END = 0x02, 0x04, 0x06, 0x07, 0x0F
_U16, _U32, _U64 = struct.Struct("<H"), struct.Struct("<I"), struct.Struct("<Q")
_CHUNK_CRC_AT = 24  # chunk body: start u64, end u64, uncompressed_size u64, then uncompressed_crc u32
_FOOTER_BODY = 20  # summary_start u64, summary_offset_start u64, summary_crc u32


@dataclass
class Problem:
    """One place where an MCAP file is damaged."""

    offset: int
    """Byte offset of the record (from the file's start)."""
    what: str
    """What is wrong, for people."""
    topics: list = field(default_factory=list)
    """Topics of the messages the record holds (as far as the file still says)."""

    def __str__(self):
        where = f" (topics {', '.join(self.topics)})" if self.topics else ""
        return f"byte {self.offset}: {self.what}{where}"


def _decompress(compression: str, data: bytes) -> bytes:
    if compression == "":
        return data
    if compression == "zstd":
        try:
            from compression import zstd
        except ImportError:
            from backports import zstd
        return zstd.decompress(data)
    if compression == "lz4":
        from lz4.frame import decompress
        return decompress(data)
    raise ValueError(f"unknown chunk compression {compression!r}")


def _records(buf, start, end):
    """Top-level records in ``buf[start:end]``: (opcode, record offset, body start, body end).

    Stops after the footer; a record whose length runs past ``end`` is yielded with body end > ``end``.
    """
    off = start
    while off + 9 <= end:
        op = buf[off]
        (length,) = _U64.unpack_from(buf, off + 1)
        body = off + 9
        yield op, off, body, body + length
        if body + length > end or op == OP_FOOTER:
            return
        off = body + length


def _chunk_parts(buf, body, body_end):
    """(crc offset, stored crc, compression, records bytes) of a chunk record body."""
    crc_at = body + _CHUNK_CRC_AT
    (crc,) = _U32.unpack_from(buf, crc_at)
    (n,) = _U32.unpack_from(buf, crc_at + 4)
    o = crc_at + 8
    compression = bytes(buf[o:o + n]).decode()
    (rlen,) = _U64.unpack_from(buf, o + n)
    start = o + n + 8
    if start + rlen > body_end:
        raise ValueError("chunk records run past the chunk")
    return crc_at, crc, compression, bytes(buf[start:start + rlen])


def _channel_topics(buf, records):
    """{channel id: topic} from the top-level channel records (the summary repeats them)."""
    topics = {}
    for op, _, body, end in records:
        if op == OP_CHANNEL:
            try:
                (cid,) = _U16.unpack_from(buf, body)
                (n,) = _U32.unpack_from(buf, body + 4)
                topics[cid] = bytes(buf[body + 8:body + 8 + n]).decode()
            except (struct.error, UnicodeDecodeError):
                continue
    return topics


def _chunk_topics(buf, records, i, topics):
    """Topics of chunk ``records[i]``, read from the message index records that follow it."""
    out = set()
    for op, _, body, _ in records[i + 1:]:
        if op != OP_MESSAGE_INDEX:
            break
        try:
            (cid,) = _U16.unpack_from(buf, body)
        except struct.error:
            break
        out.add(topics.get(cid, f"channel {cid}"))
    return sorted(out)


def add_crcs(path) -> int:
    """Write the chunk, data-section and summary CRC32s into a complete MCAP file, in place.

    Parameters
    ----------
    path : str or Path
        An MCAP file with a footer (a closed bag).

    Returns
    -------
    n_chunks : int
        Chunks given a checksum.
    """
    path = Path(path)
    buf = bytearray(path.read_bytes())
    if bytes(buf[:8]) != MAGIC or bytes(buf[-8:]) != MAGIC:
        raise ValueError(f"{path}: not a complete MCAP file")
    records = list(_records(buf, 8, len(buf) - 8))
    n = 0
    for op, off, body, end in records:
        if op == OP_CHUNK:
            crc_at, _, compression, data = _chunk_parts(buf, body, end)
            _U32.pack_into(buf, crc_at, zlib.crc32(_decompress(compression, data)))
            n += 1
        elif op == OP_DATA_END:
            _U32.pack_into(buf, body, zlib.crc32(buf[:off]))
    op, off, body, end = records[-1]
    if op == OP_FOOTER:
        summary_start, _ = struct.unpack_from("<QQ", buf, body)
        if summary_start:
            _U32.pack_into(buf, body + 16, zlib.crc32(buf[summary_start:body + 16]))
    path.write_bytes(bytes(buf))
    return n


def check_mcap(path) -> list:
    """Every damaged place of an MCAP file: bad magic, framing, chunks that do not decompress or fail
    their CRC, a data section or summary that fails its CRC.

    A CRC field of 0 is "not computed" and not checked. A file cut short (no footer) is not a problem
    here: reading it needs a repair, which :func:`lmc_msgs_py.bags.read_demo` says.

    Returns
    -------
    problems : list of :class:`Problem`
        Empty for an intact file.
    """
    path = Path(path)
    buf = memoryview(path.read_bytes())
    if bytes(buf[:8]) != MAGIC:
        return [Problem(0, "not an MCAP file (bad magic)")]
    records = list(_records(buf, 8, len(buf)))
    topics = _channel_topics(buf, records)
    problems = []
    for i, (op, off, body, end) in enumerate(records):
        if end > len(buf):
            if any(r[0] == OP_FOOTER for r in records) or bytes(buf[-8:]) == MAGIC:
                problems.append(Problem(off, f"record (opcode 0x{op:02x}) is {end - body} bytes long, past "
                                             f"the end of the file: its length field is corrupted"))
            break
        if op == OP_CHUNK:
            names = _chunk_topics(buf, records, i, topics)
            try:
                _, crc, compression, data = _chunk_parts(buf, body, end)
                raw = _decompress(compression, data)
            except Exception as exc:  # noqa: BLE001 -- any decoder error means the same: a damaged chunk
                problems.append(Problem(off, f"chunk does not decompress ({type(exc).__name__}: {exc})",
                                        names))
                continue
            if crc and zlib.crc32(raw) != crc:
                problems.append(Problem(off, "chunk fails its CRC32 check (its bytes were changed)", names))
        elif op == OP_DATA_END:
            (crc,) = _U32.unpack_from(buf, body)
            if crc and zlib.crc32(buf[:off]) != crc and not any(p.offset < off for p in problems):
                problems.append(Problem(off, "data section fails its CRC32 check (bytes outside the chunks "
                                             "were changed)"))
        elif op == OP_FOOTER:
            summary_start, _, crc = struct.unpack_from("<QQI", buf, body)
            if crc and summary_start < body and zlib.crc32(buf[summary_start:body + 16]) != crc:
                problems.append(Problem(summary_start, "summary section fails its CRC32 check (the index of the "
                                                       "chunks was changed)"))
    if bytes(buf[-8:]) == MAGIC and not any(r[0] == OP_FOOTER for r in records) and not problems:
        problems.append(Problem(len(buf) - 8, "the file ends with the MCAP magic but its records do not lead "
                                              "to the footer: a record length is corrupted"))
    return problems
