"""The MCAP log writer: McapLog.write_many packs message records itself (the mcap package's
per-message Python is most of a row's cost); the file must be the one Writer.add_message
writes, byte for byte, and read back by every reader."""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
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


@pytest.mark.parametrize("split", [0, 1, 7, 10_000], ids=["write", "one-by-one", "in-blocks", "all-at-once"])
def test_write_many_is_add_message_byte_for_byte(tmp_path, monkeypatch, split):
    """At mcap's own zstd level (3) the fast writer's file is Writer.add_message's, byte for
    byte: message records, chunks, message indexes, chunk indexes, statistics (McapLog.write
    of each message too: split 0). At its own
    level (ZSTD_LEVEL, its ZSTD_PARAMS) only the compressed bytes differ: every record read
    back is the same."""
    from mcap.records import Chunk, ChunkIndex, Footer, SummaryOffset
    from mcap.stream_reader import StreamReader
    msgs = _messages(np.random.default_rng(5))
    files = {}
    params = L.ZSTD_PARAMS
    for fast, level in ((False, 3), (True, 3), (True, L.ZSTD_LEVEL)):
        monkeypatch.setattr(L, "FAST_WRITER", fast)
        monkeypatch.setattr(L, "ZSTD_LEVEL", level)
        monkeypatch.setattr(L, "ZSTD_PARAMS", {} if level == 3 else params)   # mcap's: its level's own
        path = tmp_path / f"{fast}-{level}.mcap"
        log = L.McapLog(path, metadata={"driveline": "test"})
        assert log._fast == fast
        for i in range(0, len(msgs), split or 1):
            if split:
                log.write_many(msgs[i:i + split])
            else:
                log.write(*msgs[i])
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


def _block(driveline, seed=1):
    from hemob_mj.sim import Protocol, Simulation
    from hemob_mj.terrain import Terrain, preset_scenario
    from hemob_mj.vehicle import load_vehicle
    sim = Simulation(load_vehicle(), Terrain(preset_scenario("soil", seed=seed)), driveline, Protocol("speed", 8.0))
    sim.begin_rows(None, math.inf, False, 0)
    buf = np.empty((50, sim.row_cols["width"]))
    count, _, _ = sim.run_rows(10_000, buf)
    buf[5, sim.row_cols["O"] + sim._K.O_VMI] = math.nan           # a null among the numbers
    return sim, buf, sim.rows_columns(buf, count)


@pytest.mark.parametrize("driveline", ["conventional", "optimized", "adaptive"])
def test_compiled_records_are_write_manys_of_the_templated_messages_byte_for_byte(tmp_path, monkeypatch, driveline):
    """hemob_mj.records packs a block's records in compiled code: the file is the one
    McapLog.write_many of runner.block_messages writes, byte for byte, also where a flush
    period (0.13 s) and the chunk size (30 kB) fall inside the block."""
    from hemob_mj.runner import _register_adaptive, block_messages, block_records
    sim, buf, cols = _block(driveline)
    monkeypatch.setattr(L, "CHUNK_SIZE", 30_000)
    files = []
    for packed in (True, False):
        path = tmp_path / f"{packed}.mcap"
        log = L.McapLog(path, flush_period=0.13)
        log.register("/tf", "foxglove.FrameTransforms", {})
        if driveline == "adaptive":
            _register_adaptive(log)
        assert log.takes_records
        cc = cols
        for _ in range(3):                   # three blocks, 0.5 s apart
            if packed:
                ch = log.channels
                got = block_records(sim, buf, cc, driveline, tuple(
                    ch.get(k, -1) for k in ("/vehicle", "/wheels", "/driveline", "/adaptive", "/tf")))
                assert got is not None
                log.write_records(*got)
            else:
                log.write_many(block_messages(sim, buf, cc, driveline))
            cc = {**cc, "t": cc["t"] + 0.5}
        log.close()
        files.append(path.read_bytes())
    assert files[0] == files[1]
    with open(tmp_path / "True.mcap", "rb") as fh:
        s = make_reader(fh).get_summary()
    assert len(s.chunk_indexes) > 6 and s.statistics.message_count == 3 * 50 * (5 if driveline == "adaptive" else 4)


def test_whole_runs_log_the_same_file_with_and_without_compiled_records(tmp_path, monkeypatch):
    """runner.run's log, its blocks packed in compiled code or through write_many."""
    import hemob_mj.runner as R
    from hemob_mj.sim import Protocol
    from hemob_mj.terrain import Terrain, preset_scenario
    from hemob_mj.vehicle import load_vehicle
    v, T = load_vehicle(), Terrain(preset_scenario("meadow", seed=2))
    calls = []
    orig = R.block_records
    monkeypatch.setattr(R, "block_records", lambda *a: calls.append(1) or orig(*a))
    files = []
    for packed in (True, False):
        monkeypatch.setattr(R, "PACK_BLOCKS", packed)
        R.run(v, T, "adaptive", Protocol("speed", 8.0), 2.0, out_dir=tmp_path / str(packed))
        files.append((tmp_path / str(packed) / "run.mcap").read_bytes())
    assert files[0] == files[1] and len(calls) == 4


def test_a_python_controllers_diagnostics_keep_the_dict_path():
    """/adaptive from a Python controller's diagnostics is not templated: block_records
    declines the block (write_block then goes through write_many)."""
    from hemob_mj.runner import block_records
    sim, buf, cols = _block("conventional")
    cols = {**cols, "diag": [{"anything": 1.0}] + [None] * (len(cols["t"]) - 1)}
    assert block_records(sim, buf, cols, "conventional", (0, 1, 2, 3, 4)) is None


def test_record_templates_compile_literals_and_slots():
    from hemob_mj.records import SLOT_STAMP, compile_template
    runs, cols = compile_template(b'{"a":%b,"pct%%":"%%b",%b}', [3, SLOT_STAMP])
    assert runs == [b'{"a":', b',"pct%":"%b",', b"}"] and cols == [3, SLOT_STAMP]
    with pytest.raises(ValueError, match="directive"):
        compile_template(b"%d", [])
    with pytest.raises(ValueError, match="slots"):
        compile_template(b"%b%b", [1])


def _fixed_reference(template, a):
    import orjson

    from hemob_mj.records import splice
    return splice(template, orjson.dumps(np.ascontiguousarray(a), option=orjson.OPT_SERIALIZE_NUMPY),
                  len(a), a.shape[1])


@settings(max_examples=300, deadline=None, derandomize=True)
@given(st.lists(st.floats(min_value=-9.9e10, max_value=9.9e10, allow_nan=False) | st.sampled_from(
    [0.0, -0.0, 1e-4, -4e-5, 5e-5, 0.00049, 0.5, 1.0, 2.0005, 299.9996, math.nan, math.inf, -math.inf]),
    min_size=3, max_size=30), st.lists(st.integers(0, 4), min_size=3, max_size=3))
def test_fixed_decimal_numbers_are_orjsons_text(vals, decimals):
    """splice_fixed writes numbers rounded to 0-4 places from their digits: the bytes are
    orjson's shortest round-trip text spliced by records.splice (ties, -0.0, NaN and ±inf
    as null, the largest magnitudes it takes included)."""
    from hemob_mj.records import splice_fixed
    n = len(vals) // 3
    a = np.array(vals[:3 * n], float).reshape(n, 3)
    a = np.column_stack([np.round(a[:, c], decimals[c]) for c in range(3)])
    tpl = b'{"x":%b,"y":%b,"z":%b}'
    assert splice_fixed(tpl, a, decimals) == _fixed_reference(tpl, a)
    tpl = b'[%b,%b,%b]'                       # consecutive slots: one span of the row's numbers
    assert splice_fixed(tpl, a, decimals) == _fixed_reference(tpl, a)


def test_fixed_decimal_numbers_refuse_what_is_not_rounded_or_too_large():
    """A number not rounded to its column's places (or past FIXED_MAX) cannot be written from
    those digits: splice_fixed says so (None) and the scene takes orjson's text instead."""
    from hemob_mj.records import FIXED_MAX, splice_fixed
    tpl = b"[%b,%b]"
    assert splice_fixed(tpl, np.array([[0.1234, 1.5]]), [3, 1]) is None
    assert splice_fixed(tpl, np.array([[0.123, 2.0 * FIXED_MAX]]), [3, 1]) is None
    assert splice_fixed(tpl, np.array([[0.123, 1.5]]), [3, 1]) == b"[0.123,1.5]"
    with pytest.raises(ValueError, match="decimals"):
        splice_fixed(tpl, np.array([[0.1, 1.5]]), [5, 1])


def test_the_scene_mesh_takes_the_fixed_decimal_path(monkeypatch):
    """The run log's /scene writes its mesh's points and colours from their digits (no
    fallback to orjson's text): every number of the mesh is rounded to MESH_DECIMALS."""
    import hemob_mj.records as rec
    from hemob_mj import foxglove as fg
    from hemob_mj.sim import Protocol, Simulation
    from hemob_mj.terrain import Terrain, preset_scenario
    from hemob_mj.vehicle import load_vehicle
    calls = []
    orig = rec.splice_fixed
    monkeypatch.setattr(rec, "splice_fixed", lambda *a: calls.append(r := orig(*a)) or r)
    sim = Simulation(load_vehicle(), Terrain(preset_scenario("meadow", seed=1)), "conventional", Protocol())
    fg.scene_json(sim, x_max=60.0)
    assert len(calls) == 2 and all(c is not None and len(c) > 10_000 for c in calls)


@settings(max_examples=400, deadline=None, derandomize=True)
@given(st.lists(st.sampled_from(b",]-[0.9en\x00\xff\x2d\x5c\x5e\x2b\xac\xdd"), max_size=90), st.integers(0, 40))
def test_separators_a_word_at_a_time_are_the_bytewise_scans(chars, cap):
    """records._separators finds every ',' and ']' eight bytes a word; the bytewise scan is
    its reference: the same count and offsets, whatever the neighbours (bytes one off a
    separator, such as '-' after ',', or its bits with the top one set), the tail, or a
    capacity below the count."""
    from hemob_mj.records import PAD, _separators, _separators_bytes
    text = np.zeros(len(chars) + PAD, np.uint8)
    text[:len(chars)] = chars
    pos, ref = np.full(cap, -1, np.int64), np.full(cap, -1, np.int64)
    k = _separators(text, len(chars), pos)
    assert k == _separators_bytes(text, len(chars), ref) == sum(c in b",]" for c in chars)
    assert (pos == ref).all()


@settings(max_examples=200, deadline=None, derandomize=True)
@given(st.integers(1, 6), st.integers(1, 9), st.data())
def test_records_tokens_are_orjsons_numbers(n, width, data):
    """records._tokens cuts orjson's text of an (n, width) array into its numbers (null for
    NaN, exponents, signs), each the text Python's split of it gives."""
    import orjson

    from hemob_mj.records import _padded, _tokens
    vals = data.draw(st.lists(st.floats(allow_nan=True, allow_infinity=True, width=64),
                              min_size=n * width, max_size=n * width))
    text = orjson.dumps(np.array(vals, float).reshape(n, width), option=orjson.OPT_SERIALIZE_NUMPY)
    start, end = np.empty(n * width, np.int64), np.empty(n * width, np.int64)
    found, longest = _tokens(_padded(text), len(text), n, width, start, end)
    want = [t for row in text[2:-2].split(b"],[") for t in row.split(b",")]
    assert found == n * width and longest == max(map(len, want))
    assert [text[a:b] for a, b in zip(start, end)] == want


@pytest.mark.parametrize("text", [b"[[1,2],[3,4]", b"[[1,2],[3,4],[5,6]]", b"[[1,2,3],[4,5]]", b"[[1,2][3,4]]",
                                  b"[[1,,2],[3]]", b"[1,2],[3,4]]", b"[[1,2]],[3,4]"])
def test_records_refuse_text_that_is_not_the_arrays_layout(text):
    """Text with a number too many or too few, or brackets astray, is no (2, 2) array:
    _tokens says so, and records.splice raises instead of splicing a wrong message."""
    from hemob_mj.records import _padded, _tokens, splice
    start, end = np.empty(4, np.int64), np.empty(4, np.int64)
    assert _tokens(_padded(text), len(text), 2, 2, start, end)[0] == -1
    with pytest.raises(ValueError, match="does not hold"):
        splice(b"[%b,%b]", text, 2, 2)
    assert splice(b"[%b,%b]", b"[[1,2],[3,4]]", 2, 2) == b"[1,2],[3,4]"
