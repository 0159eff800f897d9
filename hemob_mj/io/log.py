"""The run log ``run.mcap`` (docs/reference/log.md), written by Foxglove's Python
SDK (``foxglove-sdk``: ``open_mcap``, a ``Channel`` per topic) and read back with the ``mcap``
package's public reader.

Every topic is JSON with a JSON Schema: /vehicle (hemob.VehicleState), /wheels
(hemob.WheelStates), /driveline (hemob.DrivelineState) and /adaptive with the schemas below;
/tf and /scene with Foxglove's official ones (foxglove.FrameTransforms, foxglove.SceneUpdate,
hemob_mj.io.foxglove). log_time = publish_time = simulation time in ns.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import orjson

VEHICLE_FIELDS = ("t", "x", "y", "z", "roll", "pitch", "yaw", "v_x", "omega0", "t_in", "p_in",
                  "v_a", "v_a_star", "s_delta_a", "eta_vmp", "vmi", "steer", "s_route", "e_y")
WHEEL_FIELDS = ("omega", "v_x", "slip", "f_x", "f_y", "r_z", "mu_px", "k", "f_r", "torque", "wmi",
                "sinkage", "f_rc")
DRIVELINE_FIELDS = ("t", "driveline", "u_hept", "u_hept_cmd", "t_brake", "omega_ring", "p_brake", "m_h",
                    "diff_torque_delta", "diff_speed_delta", "diff_power_loss")
# the differentials' fields: arrays of 3, center, front axle, rear axle (docs/drivelines.md)
DIFF_FIELDS = ("diff_torque_delta", "diff_speed_delta", "diff_power_loss")

_UNITS = {"t": "s", "x": "m", "y": "m", "z": "m", "roll": "rad", "pitch": "rad", "yaw": "rad",
          "v_x": "m/s", "omega0": "rad/s", "t_in": "N·m", "p_in": "W", "v_a": "m/s",
          "v_a_star": "m/s", "omega": "rad/s", "f_x": "N", "f_y": "N", "r_z": "N",
          "torque": "N·m", "sinkage": "m", "f_rc": "N", "t_brake": "N·m", "omega_ring": "rad/s", "p_brake": "W",
          "steer": "rad", "s_route": "m", "e_y": "m",
          "diff_torque_delta": "N·m", "diff_speed_delta": "rad/s", "diff_power_loss": "W"}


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
        "p_brake": _num("p_brake"), "m_h": _arr("m_h", 2),
        **{f: {"type": "array", "items": {"type": "number"}, "minItems": 3, "maxItems": 3,
               "description": f"center, front axle, rear axle (0 where there is none); {_UNITS[f]}"}
           for f in DIFF_FIELDS}})),
}


FLUSH_PERIOD = 0.5   # s of simulated time: the chunk in progress is finished and written this often
# bytes (uncompressed): a chunk is also finished past this; at ~0.25 MB a second of log, FLUSH_PERIOD
# decides where chunks end
CHUNK_SIZE = 1024 * 1024
ZSTD_LEVEL = 1       # the chunks' zstd level: the fastest of the standard ones (the SDK's default is 3)


class LogError(ValueError):
    """A file that is not a readable hemob MCAP log (CLI: exit 2)."""


def _write_options():
    from foxglove.mcap import MCAPCompression, MCAPWriteOptions
    # compression in the writing thread (no zstd worker threads: the run's CPUs step runs)
    return MCAPWriteOptions(compression=MCAPCompression.Zstd, profile="", chunk_size=CHUNK_SIZE,
                            compression_level=ZSTD_LEVEL, compression_threads=0)


class McapLog:
    """run.mcap written through Foxglove's SDK: a :class:`foxglove.Context` of the run's own,
    its MCAP writer (``foxglove.open_mcap``) and a channel per topic. Always call close()
    (also on errors) so the file is finished.

    With ``live`` (a :class:`hemob_mj.io.live.LiveView`) every topic gets a second channel
    (same topic, schema and encoding) in the view's context, which streams every message the
    file gets, paced to ``live.rate``. (Two contexts, so that the scene, logged once, can be
    sent again to a viewer that connects later without writing it into the file twice.) The
    view's server starts here, before the file is opened, once the channels of the hemob
    topics and of ``channels`` ((topic, schema name, JSON Schema text) of more topics) exist:
    give every topic of the run there (hemob_mj.io.live says why).

    The chunk in progress is finished and handed to the operating system at each multiple of
    ``flush_period`` of simulated time, so a run killed without warning (SIGKILL, power loss)
    loses at most that much: :func:`read_log` reads every complete chunk of an unfinished file."""

    def __init__(self, path: str | Path, metadata: dict[str, str] | None = None,
                 flush_period: float = FLUSH_PERIOD, live=None, channels=()):
        import foxglove
        self.path = Path(path)
        self._live = live
        topics = [(topic, name, json.dumps(schema).encode()) for topic, (name, schema) in SCHEMAS.items()]
        topics += list(channels)
        if live is not None:
            for topic, name, schema in topics:
                live.channel(topic, name, schema)
            live.start()
        self.context = foxglove.Context()
        self._flush_period = flush_period
        self._next_flush = flush_period
        self._w = foxglove.open_mcap(self.path, allow_overwrite=True, context=self.context,
                                     writer_options=_write_options())
        self._ch: dict[str, object] = {}         # the file's channel of each topic
        self._live_ch: dict[str, object] = {}    # the live view's
        self._closed = False
        for topic, name, schema in topics:
            self.register_text(topic, name, schema)
        if metadata:
            self._w.write_metadata("hemob.run", {k: str(v) for k, v in metadata.items()})
        self._w.flush()      # header and metadata on disk before the first message

    @property
    def live(self):
        """The live view this log streams to (None for a file only)."""
        return self._live

    def register(self, topic: str, schema_name: str, schema: dict) -> None:
        """A JSON channel with a JSON Schema (``schema_name``, the schema as a dict)."""
        self.register_text(topic, schema_name, json.dumps(schema).encode())

    def register_text(self, topic: str, schema_name: str, schema: bytes) -> None:
        """A JSON channel with the JSON Schema ``schema`` (its text, registered verbatim); with a
        live view, one made after construction is advertised to the viewers connected now."""
        from foxglove import Channel, Schema
        self._ch[topic] = Channel(topic, schema=Schema(name=schema_name, encoding="jsonschema", data=schema),
                                  message_encoding="json", context=self.context)
        if self._live is not None:
            self._live_ch[topic] = self._live.channel(topic, schema_name, schema)

    def has(self, topic: str) -> bool:
        return topic in self._ch

    def write(self, topic: str, t: float, msg, latch: bool = False, live_parts=None) -> None:
        """One message at simulation time ``t`` (s): a dict (JSON by orjson: NaN and ±inf are
        written as null) or its JSON bytes. ``latch``: a live view sends it again to each viewer
        that subscribes later. ``live_parts``: the messages' bytes a live view streams instead
        (a large message cut up, hemob_mj.io.foxglove.live_scene); the file gets ``msg``."""
        live = self._live
        if live is None or (not latch and live_parts is None):
            return self.write_many(((topic, t, msg),))
        data = orjson.dumps(msg, option=orjson.OPT_SERIALIZE_NUMPY) if type(msg) is dict else msg
        parts, ns = [data] if live_parts is None else list(live_parts), round(t * 1e9)
        if latch:
            live.latch(self._live_ch[topic], parts, ns)
        if t >= self._next_flush:
            self._next_flush = (int(t / self._flush_period) + 1) * self._flush_period
            self._w.flush()
        live.pace(t)
        for part in parts:
            self._live_ch[topic].log(part, log_time=ns)
        self._ch[topic].log(data, log_time=ns)

    def write_many(self, msgs) -> None:
        """Messages (topic, t, message) in log order, as :meth:`write` of each."""
        ch, dumps, opt = self._ch, orjson.dumps, orjson.OPT_SERIALIZE_NUMPY
        live, live_ch, nxt = self._live, self._live_ch, self._next_flush
        for topic, t, msg in msgs:
            if t >= nxt:
                nxt = self._next_flush = (int(t / self._flush_period) + 1) * self._flush_period
                self._w.flush()
            data, ns = dumps(msg, option=opt) if type(msg) is dict else msg, round(t * 1e9)
            if live is not None:
                live.pace(t)
                live_ch[topic].log(data, log_time=ns)
            ch[topic].log(data, log_time=ns)

    def write_rows(self, t, topics, texts) -> None:
        """Rows at the times ``t`` (s, an array), each with a message of each of ``topics``:
        ``texts``, their JSON bytes row by row (as :meth:`write_many`, the flush check once a row)."""
        chs, m = [self._ch[tp] for tp in topics], len(topics)
        live = self._live
        live_chs = [self._live_ch[tp] for tp in topics] if live is not None else None
        ns_of = np.round(t * 1e9).astype(np.int64).tolist()        # round(t·1e9) of each
        for j, (tj, ns) in enumerate(zip(t.tolist(), ns_of)):
            if tj >= self._next_flush:
                self._next_flush = (int(tj / self._flush_period) + 1) * self._flush_period
                self._w.flush()
            row = texts[j * m:(j + 1) * m]
            if live is not None:
                live.pace(tj)
                for ch, data in zip(live_chs, row):
                    ch.log(data, log_time=ns)
            for ch, data in zip(chs, row):
                ch.log(data, log_time=ns)

    def hurry(self) -> None:
        """No more pacing (the run is ending: what is left is written at once)."""
        if self._live is not None:
            self._live.rate = 0.0

    def flush(self) -> None:
        """Finish the chunk in progress and hand everything to the operating system."""
        if not self._closed:
            self._w.flush()

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            self._w.close()


def _decoder(schema, encoding: str):
    """bytes → dict for a channel's messages (every channel of a hemob log is JSON)."""
    if encoding != "json":
        raise LogError(f"messages encoded as {encoding!r} cannot be decoded")
    return orjson.loads


class _Decoders(dict):
    """A decoder per channel id, made on first use from the channel and its schema."""

    def __init__(self, schemas, channels):
        super().__init__()
        self.schemas, self.channels = schemas, channels

    def __missing__(self, cid):
        ch = self.channels[cid]
        self[cid] = dec = _decoder(self.schemas.get(ch.schema_id), ch.message_encoding)
        return dec


def read_log(path: str | Path, topics=None, with_status: bool = False):
    """Messages of each topic (every channel, or those of ``topics``), decoded from their JSON
    to dicts, in log order. A finished log is read through its index, an unfinished one (a run
    killed without warning) as a stream up to its last complete chunk. With ``with_status``:
    ``(messages, complete)``. :class:`LogError` for a file that is not MCAP at all."""
    from mcap.exceptions import McapError
    from mcap.reader import make_reader
    want = set(topics) if topics is not None else None
    out: dict[str, list[dict]] = {}
    complete = True
    try:
        fh = open(path, "rb")  # noqa: SIM115 — closed below
    except OSError as e:
        raise LogError(f"cannot read {path}: {e.strerror or e}") from None
    try:
        with fh:
            reader = make_reader(fh)
            s = reader.get_summary()
            dec = _Decoders(s.schemas, s.channels)
            for _, ch, msg in reader.iter_messages(topics=topics, log_time_order=True):
                out.setdefault(ch.topic, []).append(dec[ch.id](msg.data))
    except (McapError, OSError, ValueError, EOFError, KeyError, IndexError, AssertionError, AttributeError):
        out, complete = _read_stream(Path(path), want), False
    return (out, complete) if with_status else out


def _read_stream(path: Path, want) -> dict[str, list[dict]]:
    """Every message of every complete record, read front to back."""
    from mcap.records import Channel, Message, Schema
    from mcap.stream_reader import StreamReader
    schemas, channels = {}, {}
    rows: list[tuple[int, int, int, bytes]] = []
    with open(path, "rb") as fh:
        head = fh.read(8)
        if head != b"\x89MCAP0\r\n":
            raise LogError(f"{path.name} is not an MCAP file")
        fh.seek(0)
        try:
            for rec in StreamReader(fh, record_size_limit=2**30).records:
                if isinstance(rec, Schema):
                    schemas[rec.id] = rec
                elif isinstance(rec, Channel):
                    channels[rec.id] = rec
                elif isinstance(rec, Message):
                    ch = channels.get(rec.channel_id)
                    if ch is not None and (want is None or ch.topic in want):
                        rows.append((rec.log_time, len(rows), rec.channel_id, rec.data))
        except Exception:  # noqa: BLE001, S110 — the unfinished tail: keep what came before it
            pass
    dec = _Decoders(schemas, channels)
    out: dict[str, list[dict]] = {}
    for _, _, cid, data in sorted(rows):
        topic = channels[cid].topic
        try:
            out.setdefault(topic, []).append(dec[cid](data))
        except (orjson.JSONDecodeError, ValueError) as e:
            raise LogError(f"{path.name}: a {topic} message cannot be decoded: {e}") from None
    return out
