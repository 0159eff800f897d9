"""The run log: MCAP, JSON message encoding, JSON Schema per channel (interfaces.md).

Topics /vehicle (hemob.VehicleState), /wheels (hemob.WheelStates) and /driveline
(hemob.DrivelineState); log_time = publish_time = simulation time in ns.
"""
from __future__ import annotations

import json
import struct
import zlib
from itertools import accumulate
from pathlib import Path

import numpy as np
import orjson
import zstandard
from mcap.opcode import Opcode
from mcap.reader import make_reader
from mcap.records import Chunk, ChunkIndex
from mcap.writer import CompressionType, IndexType, Writer

from . import __version__

VEHICLE_FIELDS = ("t", "x", "y", "z", "roll", "pitch", "yaw", "v_x", "omega0", "t_in", "p_in",
                  "v_a", "v_a_star", "s_delta_a", "eta_vmp", "vmi")
WHEEL_FIELDS = ("omega", "v_x", "slip", "f_x", "f_y", "r_z", "mu_px", "k", "f_r", "torque", "wmi")
DRIVELINE_FIELDS = ("t", "driveline", "u_hept", "u_hept_cmd", "t_brake", "omega_ring", "p_brake", "m_h")

_UNITS = {"t": "s", "x": "m", "y": "m", "z": "m", "roll": "rad", "pitch": "rad", "yaw": "rad",
          "v_x": "m/s", "omega0": "rad/s", "t_in": "N·m", "p_in": "W", "v_a": "m/s",
          "v_a_star": "m/s", "omega": "rad/s", "f_x": "N", "f_y": "N", "r_z": "N",
          "torque": "N·m", "t_brake": "N·m", "omega_ring": "rad/s", "p_brake": "W"}


def _num(name, nullable=False):
    s = {"type": ["number", "null"] if nullable else "number"}
    if name in _UNITS:
        s["description"] = _UNITS[name]
    return s


def _arr(name, n=4):
    s = {"type": "array", "items": {"type": "number"}, "minItems": n, "maxItems": n}
    s["description"] = ("FL, FR, RL, RR" if n == 4 else "front, rear") + (
        f"; {_UNITS[name]}" if name in _UNITS else "")
    return s


def _schema(title, props):
    return {"title": title, "type": "object", "properties": props, "required": list(props)}


SCHEMAS = {
    "/vehicle": ("hemob.VehicleState", _schema("hemob.VehicleState",
                                               {f: _num(f) for f in VEHICLE_FIELDS})),
    "/wheels": ("hemob.WheelStates", _schema("hemob.WheelStates",
                                             {"t": _num("t"), **{f: _arr(f) for f in WHEEL_FIELDS}})),
    "/driveline": ("hemob.DrivelineState", _schema("hemob.DrivelineState", {
        "t": _num("t"), "driveline": {"type": "string"},
        "u_hept": _num("u_hept", True), "u_hept_cmd": _num("u_hept_cmd", True),
        "t_brake": _num("t_brake"), "omega_ring": _num("omega_ring"),
        "p_brake": _num("p_brake"), "m_h": _arr("m_h", 2)})),
}


FLUSH_PERIOD = 0.5   # s of simulated time: a chunk is finished and written at least this often
CHUNK_SIZE = 1024 * 1024    # bytes: a chunk is finished when it grows past this (mcap's default)
FAST_WRITER = True          # McapLog.write_many packs message records itself (tests: byte for byte)
# zstd level of the chunks the fast writer finishes. On a 10 s run's chunks (3.9 MB of JSON)
# level 1 takes half the time of mcap's own choice, level 3 (11 against 22 ms, one CPU), and
# compresses them smaller (970 against 1093 kB). Readers see no difference.
ZSTD_LEVEL = 1
# ... with a smaller hash table (2^13 entries, L1-sized) and matches of 7 bytes at least (the
# digits of JSON numbers rarely repeat for longer, the keys and literals do): on the chunks of
# 10 s soil, meadow and asphalt runs 6 % faster than level 1's own (0.73 against 0.78 µs a
# physics step, one CPU) and 1 % smaller. {} gives the level's own parameters.
ZSTD_PARAMS = {"hash_log": 13, "min_match": 7}
ZSTD_SOURCE = 256 * 1024     # bytes: the size the level's parameters are chosen for (a chunk's)
_MESSAGE = struct.Struct("<BQHIQQ")      # opcode, record length, channel, sequence, log and publish time
_MESSAGE_INDEX = struct.Struct("<BQHI")  # opcode, record length, channel, byte length of the entries
_WRITER_STATE = ("statistics", "flush", "stream", "record_builder", "chunk_indices", "enable_crcs",
                 "index_types")


def _fast_writer_fits(w) -> bool:
    """Whether ``w`` (an mcap Writer) has the private state write_many and the chunk
    finishing update, as mcap 1.x."""
    cb = getattr(w, "_Writer__chunk_builder", None)
    return (cb is not None and all(hasattr(w, "_Writer__" + a) for a in _WRITER_STATE)
            and all(hasattr(cb, a) for a in ("num_messages", "message_start_time",
                                             "message_end_time", "record_writer", "end", "reset", "count"))
            and hasattr(cb.record_writer, "_buffer"))


class LogError(ValueError):
    """A file that is not a readable hemob MCAP log (CLI: exit 2)."""


class McapLog:
    """Writes the three topics; always call close() (also on errors) so the file stays valid.

    A chunk is finished and handed to the operating system every ``FLUSH_PERIOD`` of
    simulated time, so a run killed without warning (SIGKILL, power loss) loses at most
    that much: :func:`read_log` reads every complete chunk of an unfinished file."""

    def __init__(self, path: str | Path, metadata: dict[str, str] | None = None,
                 flush_period: float = FLUSH_PERIOD):
        self.path = Path(path)
        self._fh = open(self.path, "wb")  # noqa: SIM115 — held open for the whole run, closed in close()
        self._flush_period = flush_period
        self._next_flush = flush_period
        self._w = Writer(self._fh, compression=CompressionType.ZSTD, chunk_size=CHUNK_SIZE)
        self._chunk_size = CHUNK_SIZE
        self._fast = FAST_WRITER and _fast_writer_fits(self._w)
        self._zstd = zstandard.ZstdCompressor(compression_params=zstandard.ZstdCompressionParameters.from_level(
            ZSTD_LEVEL, source_size=ZSTD_SOURCE, **ZSTD_PARAMS)) if ZSTD_PARAMS else \
            zstandard.ZstdCompressor(level=ZSTD_LEVEL)
        # the chunk in progress's message index (fast writer): channel → [(log time, offset)
        # arrays], channels in order of their first message, as the chunk builder's
        self._index: dict[int, list[np.ndarray]] = {}
        self._w.start(profile="", library=f"hemob {__version__}")
        self._ch = {}
        for topic, (name, schema) in SCHEMAS.items():
            sid = self._w.register_schema(name=name, encoding="jsonschema",
                                          data=json.dumps(schema).encode())
            self._ch[topic] = self._w.register_channel(topic=topic, message_encoding="json",
                                                       schema_id=sid)
        if metadata:
            self._w.add_metadata("hemob.run", {k: str(v) for k, v in metadata.items()})
        self._closed = False
        self._w.flush()      # header, schemas and channels on disk before the first message

    def register(self, topic: str, schema_name: str, schema: dict, encoding: str = "jsonschema") -> int:
        sid = self._w.register_schema(name=schema_name, encoding=encoding,
                                      data=json.dumps(schema).encode())
        self._ch[topic] = self._w.register_channel(topic=topic, message_encoding="json", schema_id=sid)
        return self._ch[topic]

    def has(self, topic: str) -> bool:
        return topic in self._ch

    def write(self, topic: str, t: float, msg: dict) -> None:
        """One JSON message (orjson: NaN and ±inf are written as null, as JSON has neither)."""
        data = orjson.dumps(msg, option=orjson.OPT_SERIALIZE_NUMPY)
        if self._fast:           # the fast writer keeps the chunk's message index itself
            self.write_many([(topic, t, data)])
        else:
            self._write_bytes(topic, t, data)

    def _flush_due(self, t: float) -> bool:
        """Whether a message at ``t`` starts a new flush period (the chunk before it is due)."""
        if t < self._next_flush:
            return False
        self._next_flush = (int(t / self._flush_period) + 1) * self._flush_period
        return True

    def _write_bytes(self, topic: str, t: float, data: bytes) -> None:
        if self._flush_due(t):
            self.flush()
        ns = round(t * 1e9)
        self._w.add_message(channel_id=self._ch[topic], log_time=ns, publish_time=ns, data=data)

    def write_many(self, msgs) -> None:
        """Messages (topic, t, dict or its JSON bytes) in log order, as :meth:`write` of each,
        byte for byte.
        Where the installed ``mcap`` writer's chunk builder is the one this was written
        against (:data:`FAST_WRITER`), the message records are packed here and appended to
        the chunk in progress with their index entries and statistics, as
        ``Writer.add_message`` does (that method costs ~4 µs a message in Python); otherwise
        through it."""
        ch_of, dumps = self._ch, orjson.dumps
        opt = orjson.OPT_SERIALIZE_NUMPY
        if not self._fast:
            for topic, t, msg in msgs:
                self._write_bytes(topic, t, msg if type(msg) is bytes else dumps(msg, option=opt))
            return
        msgs = list(msgs)
        ts = np.array([t for _, t, _ in msgs], float)
        nss = np.rint(ts * 1e9).astype(np.int64)
        chs = [ch_of[topic] for topic, _, _ in msgs]
        datas = [msg if type(msg) is bytes else dumps(msg, option=opt) for _, _, msg in msgs]
        pack = _MESSAGE.pack
        parts = [b""] * (2 * len(datas))
        parts[0::2] = [pack(0x05, _MESSAGE.size - 9 + len(d), ch, 0, ns, ns)
                       for d, ch, ns in zip(datas, chs, nss.tolist())]
        parts[1::2] = datas
        starts = np.array([0, *accumulate(_MESSAGE.size + len(d) for d in datas)], np.int64)
        self._write_packed(np.array(chs, np.int64), ts, nss, b"".join(parts), starts)

    @property
    def takes_records(self) -> bool:
        """Whether :meth:`write_records` packs into the file itself (the fast writer)."""
        return self._fast

    @property
    def channels(self) -> dict:
        """Channel id of each topic registered."""
        return dict(self._ch)

    def write_records(self, chs, ts, blob: bytes, starts) -> None:
        """Message records already packed (hemob_mj.records: header and JSON each, record k
        at ``blob[starts[k]:starts[k + 1]]``, on channel ``chs[k]`` at ``ts[k]`` s), in log
        order: the file is the one :meth:`write_many` of their messages writes, byte for byte."""
        ts = np.asarray(ts, float)
        self._write_packed(np.asarray(chs, np.int64), ts, np.rint(ts * 1e9).astype(np.int64), blob,
                           np.asarray(starts, np.int64))

    def _write_packed(self, chs, ts, nss, blob, starts) -> None:
        """Packed records into the file, a flush period starting at the first message at or
        after its time (the check _write_bytes makes message by message)."""
        n, i = len(ts), 0
        while i < n:
            due = ts[i:] >= self._next_flush
            k = i + int(np.argmax(due)) if due.any() else n
            self._commit_records(blob, starts, chs, nss, i, k)
            if k < n:
                self._flush_due(float(ts[k]))
                self.flush()
            i = k

    def _commit_records(self, blob, starts, chs, nss, i, n) -> None:
        """Records i..n-1 of ``blob`` into the chunk in progress, with their index entries
        and the file's statistics, as ``Writer.add_message`` of each in turn leaves them (the
        chunk finished where it would: right after the record that takes it past CHUNK_SIZE)."""
        if i >= n:
            return
        w = self._w
        st = w._Writer__statistics
        cb = w._Writer__chunk_builder
        counts = st.channel_message_counts
        view = memoryview(blob)
        while i < n:
            buf = cb.record_writer._buffer
            off = buf.tell()
            # up to the first record whose end passes CHUNK_SIZE: the chunk's last
            limit = self._chunk_size - off + int(starts[i])
            j = min(n, i + int(np.searchsorted(starts[i + 1:n + 1], limit, side="right")) + 1)
            buf.write(view[starts[i]:starts[j]])
            first = cb.num_messages == 0
            c_, t_ = chs[i:j], nss[i:j]
            offs = starts[i:j] - starts[i] + off
            idx = self._index
            entries = np.column_stack((t_, offs))
            for ch in dict.fromkeys(c_.tolist()):       # in order of first appearance, as add_message
                sel = c_ == ch
                idx.setdefault(ch, []).append(entries[sel])
                counts[ch] += int(sel.sum())
            lo, hi = int(t_.min()), int(t_.max())
            st.message_start_time = lo if st.message_count == 0 else min(lo, st.message_start_time)
            st.message_end_time = max(hi, st.message_end_time)
            st.message_count += j - i
            cb.message_start_time = lo if first else min(cb.message_start_time, lo)
            cb.message_end_time = max(cb.message_end_time, hi)
            cb.num_messages += j - i
            if cb.count > self._chunk_size:
                self._finish_chunk()
            i = j

    def _finish_chunk(self) -> None:
        """The chunk in progress written out, as the mcap Writer finishes one (its chunk
        record, its message indexes and its chunk index), compressed at ZSTD_LEVEL (ZSTD_PARAMS), and each
        message index packed in one piece instead of one call per entry."""
        w = self._w
        cb = w._Writer__chunk_builder
        if not cb or cb.num_messages == 0:
            return
        w._Writer__statistics.chunk_count += 1
        raw = cb.end()
        data = self._zstd.compress(raw)
        chunk = Chunk(compression="zstd", data=data, message_start_time=cb.message_start_time,
                      message_end_time=cb.message_end_time,
                      uncompressed_crc=zlib.crc32(raw) if w._Writer__enable_crcs else 0,
                      uncompressed_size=len(raw))
        stream, rb = w._Writer__stream, w._Writer__record_builder
        w._Writer__flush()
        start = stream.tell()
        chunk.write(rb)
        index = ChunkIndex(message_start_time=chunk.message_start_time, message_end_time=chunk.message_end_time,
                           chunk_start_offset=start, chunk_length=rb.count, message_index_offsets={},
                           message_index_length=0, compression="zstd", compressed_size=len(data),
                           uncompressed_size=len(raw))
        w._Writer__flush()
        base = stream.tell()
        if w._Writer__index_types & IndexType.MESSAGE:
            for ch, parts in self._index.items():
                index.message_index_offsets[ch] = base + rb.count
                entries = parts[0] if len(parts) == 1 else np.concatenate(parts)
                n = 16 * len(entries)
                rb.write(_MESSAGE_INDEX.pack(Opcode.MESSAGE_INDEX, 6 + n, ch, n))
                rb.write(entries.astype("<u8").tobytes())
        self._index = {}
        index.message_index_length = rb.count
        w._Writer__flush()
        w._Writer__chunk_indices.append(index)
        cb.reset()

    def flush(self) -> None:
        """Finish the chunk in progress and hand everything to the operating system."""
        if not self._closed:
            if self._fast:
                self._finish_chunk()
            self._w.flush()

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            if self._fast:
                self._finish_chunk()
            self._w.finish()
            self._fh.close()


def _decode(data: bytes):
    return orjson.loads(data)


def read_log(path: str | Path, topics=None, with_status: bool = False):
    """Messages of each topic, decoded, in log order.

    A finished log is read through its index. An unfinished one (a run killed without
    warning) is read as a stream up to its last complete chunk. With ``with_status`` the
    result is ``(messages, complete)``, ``complete`` False for an unfinished file.
    Raises :class:`LogError` for a file that is not MCAP at all."""
    from mcap.exceptions import McapError
    want = set(topics) if topics is not None else None
    out: dict[str, list[dict]] = {}
    complete = True
    try:
        fh = open(path, "rb")  # noqa: SIM115 — closed below
    except OSError as e:
        raise LogError(f"cannot read {path}: {e.strerror or e}") from None
    try:
        with fh:
            for _, ch, msg in make_reader(fh).iter_messages(topics=topics, log_time_order=True):
                out.setdefault(ch.topic, []).append(_decode(msg.data))
    except (McapError, OSError, ValueError, EOFError, KeyError, IndexError, AssertionError):
        out, complete = _read_stream(Path(path), want), False
    return (out, complete) if with_status else out


def _read_stream(path: Path, want) -> dict[str, list[dict]]:
    """Every message of every complete record, read front to back."""
    from mcap.records import Channel, Message
    from mcap.stream_reader import StreamReader
    channels: dict[int, str] = {}
    rows: list[tuple[int, int, str, bytes]] = []
    with open(path, "rb") as fh:
        head = fh.read(8)
        if head != b"\x89MCAP0\r\n":
            raise LogError(f"{path.name} is not an MCAP file")
        fh.seek(0)
        try:
            for rec in StreamReader(fh, record_size_limit=2**30).records:
                if isinstance(rec, Channel):
                    channels[rec.id] = rec.topic
                elif isinstance(rec, Message):
                    topic = channels.get(rec.channel_id)
                    if topic is not None and (want is None or topic in want):
                        rows.append((rec.log_time, len(rows), topic, rec.data))
        except Exception:  # noqa: BLE001, S110 — the unfinished tail: keep what came before it
            pass
    out: dict[str, list[dict]] = {}
    for _, _, topic, data in sorted(rows):
        try:
            out.setdefault(topic, []).append(_decode(data))
        except orjson.JSONDecodeError:
            raise LogError(f"{path.name}: a {topic} message is not JSON") from None
    return out
