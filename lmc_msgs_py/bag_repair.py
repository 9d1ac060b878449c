"""Repair of a bag whose recorder died (SIGKILL, power loss) or whose file was damaged: keep every intact
message, rebuild the MCAP summary and ``metadata.yaml``.

``lmc bag-info --repair BAG`` calls :func:`repair_bag`. The scan reads MCAP records directly, so it works on a
file without a summary or footer; a chunk that fails its CRC32 or does not decompress is skipped whole and
counted (its messages cannot be trusted), as is a compressed chunk cut short.
"""
from __future__ import annotations

import os
import shutil
import struct
import zlib
from pathlib import Path

from .bags import MCAP_MAGIC, BagError, _open_reader
from .mcap_crc import _decompress, add_crcs, check_mcap


_U16, _U32, _U64 = struct.Struct("<H"), struct.Struct("<I"), struct.Struct("<Q")
_MSG_HEAD = struct.Struct("<HIQQ")


def _str(buf, off):
    (n,) = _U32.unpack_from(buf, off)
    off += 4
    return bytes(buf[off:off + n]).decode(), off + n


def _bytes(buf, off, width=_U32):
    (n,) = width.unpack_from(buf, off)
    off += width.size
    return bytes(buf[off:off + n]), off + n


class _Scan:
    """Everything recoverable from an MCAP byte string, summary or not."""

    def __init__(self):
        self.schemas = {}  # id -> (name, encoding, data)
        self.channels = {}  # id -> (schema_id, topic, encoding, metadata dict)
        self.messages = []  # (channel_id, log_time, data)
        self.complete = False  # a footer was found
        self.lost_bytes = 0
        self.lost_chunks = 0
        self.lost_records = 0
        self.tail_good = 0  # end of the last complete record inside a chunk cut short
        self.compressions = set()  # chunk compressions seen ("" is none)

    def records(self, buf, off, end, top):
        """Parse records in buf[off:end]; returns the offset after the last complete record."""
        while off + 9 <= end:
            op = buf[off]
            (length,) = _U64.unpack_from(buf, off + 1)
            body = off + 9
            if body + length > end:
                if top and op == 0x06:
                    self.partial_chunk(buf, body, end)
                break
            self.record(op, buf, body, body + length)
            off = body + length
            if op == 0x02:
                self.complete = True
                break
        return off

    def record(self, op, buf, off, end):
        try:
            self._record(op, buf, off, end)
        except (struct.error, UnicodeDecodeError, ValueError):
            self.lost_records += 1  # a record whose fields do not parse: skip it, keep scanning
            self.lost_bytes += end - off

    def _record(self, op, buf, off, end):
        if op == 0x03:  # schema
            (sid,) = _U16.unpack_from(buf, off)
            name, o = _str(buf, off + 2)
            enc, o = _str(buf, o)
            data, _ = _bytes(buf, o)
            data.decode()  # a schema is ros2msg text: one that is not UTF-8 is damaged (ValueError)
            # the first copy wins: the data section's comes before the summary's repetition
            self.schemas.setdefault(sid, (name, enc, data))
        elif op == 0x04:  # channel
            cid, sid = struct.unpack_from("<HH", buf, off)
            topic, o = _str(buf, off + 4)
            enc, o = _str(buf, o)
            (mlen,) = _U32.unpack_from(buf, o)
            o += 4
            meta, mend = {}, o + mlen
            while o < mend:
                k, o = _str(buf, o)
                v, o = _str(buf, o)
                meta[k] = v
            self.channels.setdefault(cid, (sid, topic, enc, meta))
        elif op == 0x05:  # message
            cid, _, log_time, _ = _MSG_HEAD.unpack_from(buf, off)
            self.messages.append((cid, log_time, bytes(buf[off + 22:end])))
        elif op == 0x06:  # chunk
            inner = self.chunk_records(buf, off, end)
            if inner is not None:
                self.records(inner, 0, len(inner), False)

    @staticmethod
    def _chunk_head(buf, off):
        o = off + 8 + 8 + 8 + 4
        compression, o = _str(buf, o)
        (rlen,) = _U64.unpack_from(buf, o)
        return compression, o + 8, rlen

    def chunk_records(self, buf, off, end):
        """The chunk's records, decompressed and checked against its CRC32; None (and counted) if damaged."""
        try:
            compression, o, rlen = self._chunk_head(buf, off)
            self.compressions.add(compression)
            raw = _decompress(compression, bytes(buf[o:o + rlen]))
        except Exception:  # noqa: BLE001 -- a header or decoder error means one thing: a damaged chunk
            raw = None
        (crc,) = _U32.unpack_from(buf, off + 24)
        if raw is None or (crc and zlib.crc32(raw) != crc):
            self.lost_chunks += 1
            self.lost_bytes += end - off
            return None
        return raw

    def partial_chunk(self, buf, off, end):
        """A chunk cut short by a kill: keep its complete records if it is uncompressed."""
        try:
            compression, o, _ = self._chunk_head(buf, off)
        except (struct.error, UnicodeDecodeError):
            return
        self.compressions.add(compression)
        if compression != "" or o > end:
            self.lost_chunks += 1
            return
        self.tail_good = o + self.records(buf[o:end], 0, end - o, False)


def scan_mcap(path) -> _Scan:
    """Read every complete schema, channel and message record of an MCAP file, even one cut short."""
    buf = memoryview(Path(path).read_bytes())
    if bytes(buf[:8]) != MCAP_MAGIC:
        raise BagError(f"{path}: not an MCAP file (bad magic)")
    scan = _Scan()
    off = scan.records(buf, 8, len(buf), True)
    if not scan.complete:  # the tail after the last complete record, less what a cut chunk gave back
        scan.lost_bytes += len(buf) - max(off, scan.tail_good)
    return scan


def _msgdef_types(msgdef: str, name: str) -> dict:
    """rosbags type dict from a ros2msg schema text (the type and its dependencies)."""
    from rosbags.typesys import get_types_from_msg
    types = {}
    sep = "=" * 80
    parts = msgdef.split(sep)
    types.update(get_types_from_msg(parts[0].strip() + "\n", name))
    for part in parts[1:]:
        lines = part.strip().splitlines()
        if lines and lines[0].startswith("MSG: "):
            sub = lines[0][5:].strip()
            if "/msg/" not in sub:
                sub = sub.replace("/", "/msg/", 1)
            types.update(get_types_from_msg("\n".join(lines[1:]) + "\n", sub))
    return types


def _bag_healthy(path: Path) -> bool:
    if any(check_mcap(m) for m in sorted(path.glob("*.mcap"))):
        return False
    try:
        reader = _open_reader(path)
    except BagError:
        return False
    try:
        n = sum(1 for _ in reader.messages())
        return n == reader.message_count
    except Exception:
        return False
    finally:
        reader.close()


def repair_bag(bag_path, *, force: bool = False) -> dict:
    """Rebuild a bag whose recorder died (SIGKILL, power loss): MCAP without summary/index, metadata.yaml
    missing or stale.

    Every complete message record in the bag's MCAP file(s) is kept (also those in a chunk cut short, if it
    is uncompressed; a compressed chunk cut short is lost and counted in ``lost_chunks``), sorted by log
    time, and written to a fresh rosbag2 v9 MCAP bag in the same directory, zstd-compressed if the
    original had zstd chunks; the original files move to ``BAG/repair-backup[-N]/``.

    Parameters
    ----------
    bag_path : str or Path
        The bag directory.
    force : bool
        Rebuild even a bag that reads back fine.

    Returns
    -------
    dict
        ``bag``, ``repaired`` (False when the bag was healthy and ``force`` is False), ``messages``,
        ``counts`` {topic: n}, ``backup`` (path or None), ``lost_bytes`` (bytes of the original files in
        no intact record: damaged chunks, and the tail after the last complete record), ``lost_chunks``
        (chunks skipped: failed CRC, would not decompress, or compressed and cut short), ``sources``,
        ``compression`` ("zstd" or "none": that of the rebuilt bag).
    """
    from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin, Writer
    from rosbags.rosbag2.metadata import parse_qos
    path = Path(bag_path)
    if not path.is_dir():
        raise BagError(f"{path}: a bag to repair must be a rosbag2 directory")
    mcaps = sorted(path.glob("*.mcap"))
    if not mcaps:
        raise BagError(f"{path}: nothing to repair (no .mcap file)")
    if not force and _bag_healthy(path):
        return {"bag": str(path), "repaired": False, "messages": None, "counts": {}, "backup": None,
                "lost_bytes": 0, "lost_chunks": 0, "sources": [str(m) for m in mcaps], "compression": None}

    from rosbags.typesys import Stores, get_typestore
    store = get_typestore(Stores.ROS2_JAZZY)
    messages, lost_bytes, lost_chunks, compressions = [], 0, 0, set()
    connections = {}  # (topic, type) -> (msgdef, qos text)
    for seq, m in enumerate(mcaps):
        scan = scan_mcap(m)
        lost_bytes += scan.lost_bytes
        lost_chunks += scan.lost_chunks
        compressions |= scan.compressions
        for cid, log_time, data in scan.messages:
            ch = scan.channels.get(cid)
            if ch is None or ch[0] not in scan.schemas:
                continue
            sname, _, sdata = scan.schemas[ch[0]]
            key = (ch[1], sname)
            connections.setdefault(key, (sdata.decode(), ch[3].get("offered_qos_profiles", "")))
            messages.append((log_time, seq, key, data))
    messages.sort(key=lambda x: (x[0], x[1]))

    tmp_root = path.parent / f".{path.name}.repair-{os.getpid()}"
    if tmp_root.exists():
        shutil.rmtree(tmp_root)
    tmp_root.mkdir()
    new_bag = tmp_root / path.name
    compression = "zstd" if "zstd" in compressions else "none"
    writer = Writer(new_bag, version=9, storage_plugin=StoragePlugin.MCAP)
    if compression == "zstd":
        writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
    writer.open()
    counts = {}
    try:
        conns = {}
        for (topic, msgtype), (msgdef, qos_text) in connections.items():
            if msgtype not in store.fielddefs:
                try:
                    store.register(_msgdef_types(msgdef, msgtype))
                except Exception as exc:
                    raise BagError(f"{path}: cannot rebuild type {msgtype} of {topic}: {exc}") from exc
            try:
                qos = parse_qos(qos_text) if qos_text else []
            except Exception:
                qos = []
            conns[(topic, msgtype)] = writer.add_connection(topic, msgtype, msgdef=msgdef,
                                                            rihs01=store.hash_rihs01(msgtype),
                                                            offered_qos_profiles=qos)
            counts[topic] = 0
        for log_time, _, key, data in messages:
            writer.write(conns[key], log_time, data)
            counts[key[0]] += 1
    except BaseException:
        writer.close()
        shutil.rmtree(tmp_root, ignore_errors=True)
        raise
    writer.close()
    add_crcs(new_bag / f"{new_bag.name}.mcap")

    backup = path / "repair-backup"
    k = 2
    while backup.exists():
        backup = path / f"repair-backup-{k}"
        k += 1
    backup.mkdir()
    for f in list(path.iterdir()):
        if f.is_file() and (f.suffix == ".mcap" or f.name == "metadata.yaml"):
            shutil.move(str(f), str(backup / f.name))
    for f in new_bag.iterdir():
        shutil.move(str(f), str(path / f.name))
    shutil.rmtree(tmp_root, ignore_errors=True)
    return {"bag": str(path), "repaired": True, "messages": len(messages), "counts": counts,
            "backup": str(backup), "lost_bytes": lost_bytes, "lost_chunks": lost_chunks,
            "sources": [str(m) for m in mcaps], "compression": compression}


def format_repair(result: dict) -> str:
    """One or two lines for people about :func:`repair_bag`'s result."""
    if not result["repaired"]:
        return f"{result['bag']}: healthy, nothing to repair"
    return (f"{result['bag']}: rebuilt with {result['messages']} messages "
            f"({', '.join(f'{t} {n}' for t, n in sorted(result['counts'].items()))}); "
            f"original kept in {result['backup']}; {result['lost_bytes']} bytes held no intact "
            f"record" + (f"; {result['lost_chunks']} damaged chunk(s) skipped"
                          if result["lost_chunks"] else ""))


