"""The MCAP log writer: McapLog.write_many packs message records itself (the mcap package's
per-message Python is most of a row's cost); the file must be the one Writer.add_message
writes, byte for byte, and read back by every reader."""
from __future__ import annotations

import math

import numpy as np
import pytest
from mcap.reader import make_reader

import hemob_mj.log as L


def _messages(rng):
    msgs = []
    for j in range(400):                      # 4 s at 100 Hz: flushes every 0.5 s
        t = j * 0.01
        msgs.append(("/vehicle", t, {"t": t, "x": float(rng.normal()), "v_x": math.nan if j == 7 else 1.5}))
        msgs.append(("/wheels", t, {"t": t, "omega": rng.normal(size=4).tolist()}))
        if j == 123:                          # bigger than a chunk: finished right after it
            msgs.append(("/driveline", t, {"t": t, "blob": rng.normal(size=200_000).tolist()}))
        msgs.append(("/driveline", t, {"t": t, "u_hept": None, "m_h": np.arange(2.0)}))
    return msgs


@pytest.mark.parametrize("split", [1, 7, 10_000], ids=["one-by-one", "in-blocks", "all-at-once"])
def test_write_many_is_add_message_byte_for_byte(tmp_path, monkeypatch, split):
    """At mcap's own zstd level (3) the fast writer's file is Writer.add_message's, byte for
    byte: message records, chunks, message indexes, chunk indexes, statistics. At its own
    level (ZSTD_LEVEL) only the compressed bytes differ: every record read back is the same."""
    from mcap.records import Chunk, ChunkIndex, Footer, SummaryOffset
    from mcap.stream_reader import StreamReader
    msgs = _messages(np.random.default_rng(5))
    files = {}
    for fast, level in ((False, 3), (True, 3), (True, L.ZSTD_LEVEL)):
        monkeypatch.setattr(L, "FAST_WRITER", fast)
        monkeypatch.setattr(L, "ZSTD_LEVEL", level)
        path = tmp_path / f"{fast}-{level}.mcap"
        log = L.McapLog(path, metadata={"driveline": "test"})
        assert log._fast == fast
        for i in range(0, len(msgs), split):
            log.write_many(msgs[i:i + split])
        log.close()
        files[fast, level] = path
    assert files[True, 3].read_bytes() == files[False, 3].read_bytes()

    def records(path):       # the records, chunks opened; offsets and sizes that move dropped
        with open(path, "rb") as fh:
            return [r for r in StreamReader(fh, validate_crcs=True).records
                    if not isinstance(r, (Chunk, ChunkIndex, Footer, SummaryOffset))]
    assert L.ZSTD_LEVEL != 3 and records(files[True, L.ZSTD_LEVEL]) == records(files[False, 3])
    assert files[True, L.ZSTD_LEVEL].read_bytes() != files[False, 3].read_bytes()
    with open(files[True, L.ZSTD_LEVEL], "rb") as fh, open(files[False, 3], "rb") as gh:
        a, b = make_reader(fh).get_summary(), make_reader(gh).get_summary()
    assert a.statistics == b.statistics and len(a.chunk_indexes) == len(b.chunk_indexes) > 8
    for ca, cb in zip(a.chunk_indexes, b.chunk_indexes):
        assert (ca.message_start_time, ca.message_end_time, ca.uncompressed_size, sorted(ca.message_index_offsets)) == \
            (cb.message_start_time, cb.message_end_time, cb.uncompressed_size, sorted(cb.message_index_offsets))
    files = {True: files[True, L.ZSTD_LEVEL]}
    with open(files[True], "rb") as fh:
        got = [(ch.topic, m.log_time) for _, ch, m in make_reader(fh).iter_messages()]
    assert len(got) == len(msgs) and got[0] == ("/vehicle", 0)
    out = L.read_log(files[True])
    assert [m["t"] for m in out["/wheels"]] == [j * 0.01 for j in range(400)]
    assert out["/vehicle"][7]["v_x"] is None                # NaN written as null


def test_the_installed_mcap_writer_takes_the_fast_path(tmp_path):
    """write_many relies on the chunk builder of mcap 1.x; if an upgrade changes it, the log
    falls back to Writer.add_message (correct, slower): this test says so."""
    log = L.McapLog(tmp_path / "r.mcap")
    try:
        assert log._fast
    finally:
        log.close()


@pytest.mark.parametrize("driveline", ["conventional", "non-optimized", "optimized", "adaptive"])
def test_a_blocks_templated_messages_are_orjsons_bytes_of_the_row_dicts(driveline):
    """runner.block_messages encodes a rows block from templates and one orjson pass over an
    array: every message must be the bytes orjson makes of the row's dicts (reference:
    block_messages_of_dicts), NaN (null) and None included."""
    import orjson

    from hemob_mj.runner import block_messages, block_messages_of_dicts
    from hemob_mj.sim import Protocol, Simulation
    from hemob_mj.terrain import Terrain, preset_scenario
    from hemob_mj.vehicle import load_vehicle
    v = load_vehicle()
    sim = Simulation(v, Terrain(preset_scenario("soil", seed=1)), driveline, Protocol("speed", 8.0))
    sim.begin_rows(None, math.inf, False, 0)
    buf = np.empty((50, sim.row_cols["width"]))
    for _ in range(2):
        count, _, _ = sim.run_rows(10_000, buf)
    buf[3, sim.row_cols["O"] + sim._K.O_ETA] = math.nan        # a non-finite value: null
    cols = sim.rows_columns(buf, count)
    got, ref = block_messages(sim, buf, cols, driveline), block_messages_of_dicts(sim, buf, cols, driveline)
    assert [m[:2] for m in got] == [m[:2] for m in ref]
    assert ("/adaptive" in {m[0] for m in got}) == (driveline == "adaptive")
    # the kernel's adaptive controller: its /adaptive messages come from a template too
    assert all(type(m[2]) is bytes for m in got)
    for (topic, _, a), (_, _, b) in zip(got, ref):
        assert (a if isinstance(a, bytes) else orjson.dumps(a)) == orjson.dumps(b, option=orjson.OPT_SERIALIZE_NUMPY), topic
    assert b'"eta_vmp":null' in got[4 * 3 + (3 if driveline == "adaptive" else 0)][2]
