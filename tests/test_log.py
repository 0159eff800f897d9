"""The run log (docs/reference/log.md; exit codes): written by
Foxglove's SDK, read back by the mcap package's reader. Every message must be the run's rows,
every channel JSON with its JSON Schema: the hemob.* ones, and for /tf and /scene Foxglove's
official schemas (the texts of the npm package @foxglove/schemas shipped in
hemob_mj/schemas/foxglove/, checked field by field against Foxglove's own protobuf
definitions, foxglove-schemas-protobuf, never against the project's copies); every channel
readable back, also from an unfinished file."""
from __future__ import annotations

import copy
import json
import math
from pathlib import Path

import jsonschema
import numpy as np
import orjson
import pytest
import hemob_mj
from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
from google.protobuf.descriptor import FieldDescriptor
from mcap.reader import make_reader

import hemob_mj.io.log as L
from hemob_mj import foxglove as fg
from hemob_mj.engine.runner import make_simulation, run
from hemob_mj.engine.sim import Protocol
from hemob_mj.physics.terrain import Terrain, preset_scenario
from hemob_mj.inputs.vehicle import load_vehicle

V = load_vehicle()
# docs/reference/log.md's table, written out here (not taken from the code under test)
FIELDS = {
    "/vehicle": ("hemob.VehicleState", ["t", "x", "y", "z", "roll", "pitch", "yaw", "v_x", "omega0", "t_in",
                                        "p_in", "v_a", "v_a_star", "s_delta_a", "eta_vmp", "vmi", "steer",
                                        "s_route", "e_y"]),
    # and docs/soils.md: sinkage and f_rc (logged on every run: 0 on Eq. 15 terrain)
    "/wheels": ("hemob.WheelStates", ["t", "omega", "v_x", "slip", "f_x", "f_y", "r_z", "mu_px", "k", "f_r",
                                      "torque", "wmi", "sinkage", "f_rc"]),
    "/driveline": ("hemob.DrivelineState", ["t", "driveline", "u_hept", "u_hept_cmd", "t_brake", "omega_ring",
                                            "p_brake", "m_h",
                                            # docs/reference/log.md's differentials (docs/drivelines.md)
                                            "diff_torque_delta", "diff_speed_delta", "diff_power_loss"]),
}
# Foxglove's own definitions of /tf's and /scene's messages (its protobuf package)
OFFICIAL = {"/tf": FrameTransforms, "/scene": SceneUpdate}
SHIPPED = Path(hemob_mj.__file__).parent / "schemas" / "foxglove"    # the package's schema files


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """2 s runs, adaptive (its /adaptive channel) and conventional (null u_hept), and a rerun."""
    out = {}
    for name, driveline, terrain in (("adaptive", "adaptive", "soil"), ("again", "adaptive", "soil"),
                                     ("conventional", "conventional", "meadow")):
        d = tmp_path_factory.mktemp(name)
        T = Terrain(preset_scenario(terrain, seed=2))
        res = run(V, T, driveline, Protocol("speed", 8.0), 2.0, out_dir=d)
        out[name] = (d / "run.mcap", res)
    return out


def _raw(path):
    """(topic, schema, channel, message) of every message, in the file's order."""
    with open(path, "rb") as fh:
        r = make_reader(fh)
        return [(ch.topic, sc, ch, m) for sc, ch, m in r.iter_messages()]


def _same(a, b):
    """Equal bit for bit (signed zeros too), a logged null for a NaN row value."""
    if isinstance(b, (list, tuple, np.ndarray)):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    if b is None or (isinstance(b, float) and math.isnan(b)):
        return a is None
    if isinstance(b, float):
        return type(a) is float and a == b and math.copysign(1.0, a) == math.copysign(1.0, b)
    return a == b


@pytest.mark.parametrize("name", ["adaptive", "conventional"])
def test_the_json_messages_are_the_rows(runs, name):
    """/vehicle, /wheels, /driveline and /adaptive, row for row, are the run's history: every
    field of docs/reference/log.md, every value bit for bit (NaN as null)."""
    path, res = runs[name]
    rows = res.history.rows
    log = L.read_log(path)
    n = len(rows["t"])
    assert n == 200
    for topic, (_, fields) in FIELDS.items():
        msgs = log[topic]
        assert len(msgs) == n and all(list(m) == fields for m in msgs), topic
    for j in range(n):
        t = rows["t"][j]
        assert all(log[tp][j]["t"] == t for tp in FIELDS)
        veh, whl, drv = log["/vehicle"][j], log["/wheels"][j], log["/driveline"][j]
        assert all(_same(veh[k], rows[k][j]) for k in FIELDS["/vehicle"][1]), j
        assert all(_same(whl[k], rows["w_" + k][j]) for k in FIELDS["/wheels"][1][1:]), j
        assert drv["driveline"] == name
        assert all(_same(drv[k], rows[k][j]) for k in FIELDS["/driveline"][1][2:]), j
    assert (log["/driveline"][0]["u_hept"] is None) == (name == "conventional")
    if name == "adaptive":
        ad = log["/adaptive"]
        assert len(ad) == n and set(ad[0]) == {"t", "mu_hat", "k_hat", "u_choice", "mu_true", "k_true"}
        assert all(_same(ad[j][k], rows["diag"][j][k]) for j in range(n) for k in rows["diag"][j])
    else:
        assert "/adaptive" not in log


@pytest.mark.slow
def test_json_channels_carry_their_json_schemas_and_time_stamps(runs):
    """Each hemob.* channel: JSON, its JSON Schema by name, every message valid against it;
    log_time = publish_time = the message's t in ns; JSON payloads are orjson's canonical text."""
    path, _ = runs["adaptive"]
    seen = set()
    for topic, sc, ch, m in _raw(path):
        if topic not in FIELDS and topic != "/adaptive":
            continue
        seen.add(topic)
        assert ch.message_encoding == "json" and sc.encoding == "jsonschema"
        schema = orjson.loads(sc.data)
        if topic in FIELDS:
            assert sc.name == FIELDS[topic][0] and schema["required"] == FIELDS[topic][1]
        msg = orjson.loads(m.data)
        jsonschema.validate(msg, schema)
        assert m.log_time == m.publish_time == round(msg["t"] * 1e9)
        assert orjson.dumps(msg) == m.data
    assert seen == {*FIELDS, "/adaptive"}


_SCALARS = {FieldDescriptor.TYPE_DOUBLE: "number", FieldDescriptor.TYPE_FLOAT: "number",
            FieldDescriptor.TYPE_STRING: "string", FieldDescriptor.TYPE_BYTES: "string",
            FieldDescriptor.TYPE_BOOL: "boolean", **{t: "integer" for t in (
                FieldDescriptor.TYPE_INT32, FieldDescriptor.TYPE_INT64, FieldDescriptor.TYPE_UINT32,
                FieldDescriptor.TYPE_UINT64, FieldDescriptor.TYPE_FIXED32, FieldDescriptor.TYPE_FIXED64,
                FieldDescriptor.TYPE_SINT32, FieldDescriptor.TYPE_SINT64)}}
_TIMES = {"google.protobuf.Timestamp": "time", "google.protobuf.Duration": "duration"}


def _repeated(f) -> bool:
    rep = getattr(f, "is_repeated", None)       # protobuf >= 6 (its label is gone in 7)
    return rep if rep is not None else f.label == f.LABEL_REPEATED


def _differences(schema: dict, desc, path: str) -> list[str]:
    """Where a JSON Schema of a message departs from Foxglove's protobuf descriptor of it:
    its title, property names, and each property's array-ness, nesting, type and enum values,
    recursively (times as Foxglove's JSON {sec, nsec})."""
    out = []
    if schema.get("title") != desc.full_name or schema.get("type") != "object":
        out.append(f"{path}: {schema.get('title')} is not the object {desc.full_name}")
    props = schema.get("properties", {})
    fields = {f.name: f for f in desc.fields}
    if set(props) != set(fields):
        return out + [f"{path}: properties {sorted(props)} != fields {sorted(fields)}"]
    for name, f in fields.items():
        p, where = props[name], f"{path}.{name}"
        if _repeated(f):
            if p.get("type") != "array":
                out.append(f"{where}: not an array")
                continue
            p, where = p["items"], where + "[]"
        elif p.get("type") == "array":
            out.append(f"{where}: an array of a single field")
            continue
        if f.message_type is not None and f.message_type.full_name in _TIMES:
            sub = p.get("properties", {})
            if p.get("title") != _TIMES[f.message_type.full_name] or set(sub) != {"sec", "nsec"} \
                    or any(v.get("type") != "integer" for v in sub.values()):
                out.append(f"{where}: not Foxglove's {_TIMES[f.message_type.full_name]}")
        elif f.message_type is not None:
            out += _differences(p, f.message_type, where)
        elif f.enum_type is not None:
            got = {(c.get("title"), c.get("const")) for c in p.get("oneOf", ())}
            if got != {(v.name, v.number) for v in f.enum_type.values}:    # (nested in protobuf:
                out.append(f"{where}: not the enum {f.enum_type.full_name}")  # its name differs)
        elif p.get("type") != _SCALARS[f.type]:
            out.append(f"{where}: {p.get('type')} is not {_SCALARS[f.type]}")
    return out


@pytest.mark.parametrize("topic", sorted(OFFICIAL))
def test_the_shipped_schemas_are_foxglove_s_whole_definitions(topic):
    """The shipped JSON Schema of /tf and /scene has every message, field, nesting and
    array-ness of Foxglove's own protobuf definition (foxglove-schemas-protobuf, an
    independent package), so neither is a reduced copy; a schema with a field dropped fails."""
    desc = OFFICIAL[topic].DESCRIPTOR
    schema = json.loads((SHIPPED / f"{desc.name}.json").read_bytes())
    assert _differences(schema, desc, desc.name) == []
    # the comparison sees a field gone, deep down too
    reduced = copy.deepcopy(schema)
    item = reduced["properties"]["transforms" if topic == "/tf" else "entities"]["items"]
    if topic == "/tf":
        del item["properties"]["rotation"]["properties"]["w"]
    else:
        del item["properties"]["triangles"]["items"]["properties"]["colors"]
    assert _differences(reduced, desc, desc.name)


@pytest.mark.parametrize("name", ["adaptive", "conventional"])
def test_tf_and_scene_are_json_valid_against_foxglove_s_official_schemas(runs, name):
    """/tf and /scene: JSON under the schema names foxglove.FrameTransforms and
    foxglove.SceneUpdate, each channel's schema the shipped official text byte for byte, and
    every message of the run valid against it; /tf's frames in order, stamped with the log
    time; the scene's six entities."""
    path, _ = runs[name]
    raw = [r for r in _raw(path) if r[0] in OFFICIAL]
    assert {r[0] for r in raw} == set(OFFICIAL) and sum(r[0] == "/scene" for r in raw) == 1
    validators = {}
    for topic, sc, ch, m in raw:
        name = OFFICIAL[topic].DESCRIPTOR.name
        assert ch.message_encoding == "json" and sc.encoding == "jsonschema"
        assert sc.name == f"foxglove.{name}" and sc.data == (SHIPPED / f"{name}.json").read_bytes()
        if topic not in validators:
            schema = json.loads(sc.data)
            validators[topic] = jsonschema.validators.validator_for(schema)(schema)
        msg = orjson.loads(m.data)
        validators[topic].validate(msg)
        assert orjson.dumps(msg) == m.data
        if topic == "/tf":
            assert [(f["parent_frame_id"], f["child_frame_id"]) for f in msg["transforms"]] == \
                [("world", "chassis")] + [("chassis", c) for c in ("FL", "FR", "RL", "RR")]
            assert all(f["timestamp"]["sec"] * 10**9 + f["timestamp"]["nsec"] == m.log_time == m.publish_time
                       for f in msg["transforms"])
        else:
            ents = {e["id"]: e for e in msg["entities"]}
            assert set(ents) == {"terrain", "chassis", "tire_FL", "tire_FR", "tire_RL", "tire_RR"}
            tri = ents["terrain"]["triangles"][0]
            assert len(tri["indices"]) % 3 == 0 and max(tri["indices"]) < len(tri["points"]) \
                == len(tri["colors"]) > 1000
            assert all(e["frame_locked"] == (e["id"] != "terrain") for e in msg["entities"])
            assert ents["tire_FL"]["frame_id"] == "FL" and len(ents["tire_FL"]["cylinders"]) == 1


def test_tf_is_the_vehicle_pose_and_read_log_gives_foxglove_field_names(runs):
    path, _ = runs["adaptive"]
    log = L.read_log(path)
    assert len(log["/tf"]) == len(log["/vehicle"])
    for tf, veh in zip(log["/tf"], log["/vehicle"]):
        ch = tf["transforms"][0]
        assert ch["timestamp"] == fg.stamp(veh["t"])
        xy = (ch["translation"]["x"], ch["translation"]["y"])
        assert xy == pytest.approx((veh["x"], veh["y"]), abs=1e-9)
        q = [ch["rotation"][k] for k in "xyzw"]
        assert math.isclose(sum(a * a for a in q), 1.0, rel_tol=1e-9)
    scene = log["/scene"][0]
    assert set(scene) == {"deletions", "entities"}
    assert {"metadata", "arrows", "cubes", "spheres", "cylinders", "lines", "triangles", "texts",
            "models"} <= set(scene["entities"][0])


def test_the_block_paths_tf_is_the_simulation_state(tmp_path):
    """The frames of a row (the rows' kstate.tf_frames, which the default engine, the plugin,
    fills) in /tf are foxglove.tf_values of the simulator's poses at that row, bit for bit: the
    last row of a block against the state."""
    from hemob_mj.engine.runner import block_messages
    sim = make_simulation("auto", V, Terrain(preset_scenario("soil", seed=1)), "optimized", Protocol("speed", 8.0))
    assert sim.engine == "plugin"
    sim.begin_rows(None, math.inf, False, 0)
    buf = np.empty((50, sim.row_cols["width"]))
    count, _, _ = sim.run_rows(10_000, buf)
    buf[3, sim.row_cols["O"] + sim._K.O_ETA] = math.nan        # a non-finite value: null
    msgs = block_messages(sim, buf, sim.rows_columns(buf, count), "optimized")
    d, b = sim.data, sim.tf_bodies
    want = fg.tf_values(d.xpos[b].tolist(), d.xquat[b].tolist(), d.xmat[b][0].tolist())
    tf = orjson.loads(msgs[-1][2])["transforms"]
    got = [f[k][c] for f in tf for k, c in (("translation", "x"), ("translation", "y"), ("translation", "z"),
                                            ("rotation", "x"), ("rotation", "y"), ("rotation", "z"),
                                            ("rotation", "w"))]
    assert msgs[-1][0] == "/tf" and got == want
    assert msgs[-1][2] == orjson.dumps(fg.frame_transforms(want, msgs[-1][1]))
    assert orjson.loads(msgs[4 * 3][2])["eta_vmp"] is None


def test_chunks_hold_at_most_a_flush_period(runs):
    """Each chunk of a run holds at most FLUSH_PERIOD (≤ 1 s) of simulated time, so that a
    run killed without warning loses at most that much (what sits in the unfinished chunk)."""
    assert L.FLUSH_PERIOD <= 1.0
    path, _ = runs["adaptive"]
    with open(path, "rb") as fh:
        chunks = make_reader(fh).get_summary().chunk_indexes
    assert len(chunks) >= 4
    spans = [(c.message_end_time - c.message_start_time) / 1e9 for c in chunks]
    assert max(spans) < L.FLUSH_PERIOD + 0.0105


def test_an_unfinished_file_gives_back_every_channel_of_its_complete_chunks(runs, tmp_path):
    """A file cut anywhere (as SIGKILL leaves it) reads back as a stream: every channel, /tf
    and /scene included, each message as in the finished file, up to the last complete chunk."""
    path, _ = runs["adaptive"]
    data = path.read_bytes()
    full = L.read_log(path)
    with open(path, "rb") as fh:
        chunks = make_reader(fh).get_summary().chunk_indexes
    for cut in (chunks[1].chunk_start_offset + chunks[1].chunk_length + 7,
                (chunks[2].chunk_start_offset + chunks[3].chunk_start_offset) // 2):
        part = tmp_path / f"cut{cut}.mcap"
        part.write_bytes(data[:cut])
        got, complete = L.read_log(part, with_status=True)
        assert not complete and set(got) == set(full)
        for topic, msgs in got.items():
            assert msgs == full[topic][:len(msgs)], topic
        last = got["/vehicle"][-1]["t"]
        done = max(c.message_end_time for c in chunks if c.chunk_start_offset + c.chunk_length <= cut) / 1e9
        assert last == pytest.approx(done, abs=1e-9)


def test_the_same_seed_logs_the_same_messages_bit_for_bit(runs):
    a, b = _raw(runs["adaptive"][0]), _raw(runs["again"][0])
    assert len(a) == len(b) > 1000
    assert all((x[0], x[3].log_time, x[3].data) == (y[0], y[3].log_time, y[3].data) for x, y in zip(a, b))


def test_write_encodes_dicts_with_nan_as_null_and_takes_bytes_as_they_are(tmp_path):
    log = L.McapLog(tmp_path / "r.mcap", metadata={"driveline": "test"})
    log.write("/vehicle", 0.01, {"t": 0.01, "x": math.nan, "m": np.arange(2.0)})
    log.write("/vehicle", 0.02, b'{"t":0.02}')
    log.close()
    want = {"/vehicle": [{"t": 0.01, "x": None, "m": [0.0, 1.0]}, {"t": 0.02}]}
    assert L.read_log(tmp_path / "r.mcap") == want
    with open(tmp_path / "r.mcap", "rb") as fh:
        meta = list(make_reader(fh).iter_metadata())
    assert [(m.name, m.metadata) for m in meta] == [("hemob.run", {"driveline": "test"})]


def test_read_log_refuses_what_is_not_mcap(tmp_path):
    (tmp_path / "x.mcap").write_bytes(b"not an mcap file at all")
    with pytest.raises(L.LogError, match="not an MCAP"):
        L.read_log(tmp_path / "x.mcap")
    with pytest.raises(L.LogError, match="cannot read"):
        L.read_log(tmp_path / "missing.mcap")
