"""The live view as viewers meet it (docs/reference/commands.md, live view): every viewer that
subscribes to what is advertised gets /vehicle, Foxglove's own client library
(@foxglove/ws-protocol, under node) connecting 20 times to one run, the first as soon as the
port opens; and every live message is under the 1 MiB that WebSocket clients take by default,
the scene cut into parts that together are the run.mcap's /scene.

The npm packages are installed here, into this session's temporary folder (npm's own cache
makes a second install quick); without node and npm those tests are skipped."""
from __future__ import annotations

import json
import os
import shutil
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import orjson
import pytest

from hemob_mj.io import foxglove as fg
from hemob_mj.io.log import read_log

from conftest import stderr_tail

websockets = pytest.importorskip("websockets")
from websockets.sync.client import connect  # noqa: E402

HERE = Path(__file__).parent
ROUTE = HERE.parent / "examples" / "route_s_bend.toml"     # its /scene: 4.5 MB in run.mcap
# Foxglove's WebSocket client library and the WebSocket package it runs over in node, pinned
NPM_PACKAGES = ("@foxglove/ws-protocol@0.8.0", "ws@8.18.3")
SUBPROTOCOL = "foxglove.sdk.v1"
MESSAGE_DATA = 0x01
TOPICS = {"/vehicle", "/wheels", "/driveline", "/adaptive", "/tf", "/scene"}
VIEWERS = 20
WAIT_S = 1.0           # a viewer's /vehicle after it subscribed, at most
MIB = 1 << 20          # the websockets client's default max_size (and Foxglove's note on it)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="session")
def ws_protocol(tmp_path_factory):
    """The folder of node_modules holding @foxglove/ws-protocol and ws (npm install, pinned)."""
    node, npm = shutil.which("node"), shutil.which("npm")
    if node is None or npm is None:
        pytest.skip("node and npm are needed to run Foxglove's client library @foxglove/ws-protocol")
    prefix = tmp_path_factory.mktemp("npm")
    r = subprocess.run([npm, "install", "--prefix", str(prefix), "--no-save", "--no-package-lock",
                        "--no-audit", "--no-fund", "--ignore-scripts", "--prefer-offline", *NPM_PACKAGES],
                       capture_output=True, text=True, timeout=300)
    if r.returncode != 0 or not (prefix / "node_modules" / "@foxglove" / "ws-protocol").is_dir():
        pytest.fail(f"npm install {' '.join(NPM_PACKAGES)} failed: {(r.stderr or r.stdout)[-2000:]}")
    return node, prefix / "node_modules"


@pytest.fixture(scope="module")
def live_run(tmp_path_factory, ws_protocol):
    """``hemob simulate --live`` of the route example with the adaptive controller (/adaptive
    too), paced at real time; yields (port, process, run folder) while it runs."""
    tmp = tmp_path_factory.mktemp("live")
    port, out = free_port(), tmp / "run"
    proc = subprocess.Popen(
        [sys.executable, "-m", "hemob_mj", "simulate", "--driveline", "adaptive", "--terrain", str(ROUTE),
         "--speed", "8", "--duration", "30", "--quiet", "--live", "--port", str(port), "--rate", "1",
         "--out", str(out)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=tmp,
        env=dict(os.environ, PYTHONUNBUFFERED="1"))
    try:
        yield port, proc, out
    finally:
        proc.kill()
        proc.communicate()


@pytest.mark.slow
def test_twenty_viewers_subscribing_at_once_to_what_is_advertised_each_get_vehicle(live_run, ws_protocol):
    """Foxglove's client connects 20 times, one connection after another, the first as soon
    as the port opens (the run is starting). Each subscribes to every channel in each
    advertisement as it comes and gets /vehicle within 1 s. Each is advertised every channel
    of the run in its first advertisement: none is made while a viewer is connected, where
    the SDK's server could refuse the viewer's subscription to it ("Unknown channel ID")."""
    port, proc, _ = live_run
    node, modules = ws_protocol
    r = subprocess.run([node, str(HERE / "live_client.cjs"), f"ws://127.0.0.1:{port}", str(VIEWERS), "1",
                        str(round(WAIT_S * 1000)), "120000"],
                       capture_output=True, text=True, timeout=180, env=dict(os.environ, NODE_PATH=str(modules)))
    assert r.returncode == 0, r.stderr[-3000:]
    viewers = [json.loads(line) for line in r.stdout.splitlines()]
    assert len(viewers) == VIEWERS, (r.stdout[-2000:], r.stderr[-2000:],
                                    proc.poll() is not None and stderr_tail(proc.stderr.read()))
    failed = [v for v in viewers if not v["ok"]]
    assert not failed, failed
    for v in viewers:
        assert set(v["advertised"]) == TOPICS and set(v["first"]) == TOPICS, v
        assert v["status"] == [] and v["ms"] <= WAIT_S * 1000, v


@pytest.mark.slow
def test_every_live_message_is_under_1_mib_and_the_scene_s_parts_are_run_mcap_s_scene(live_run):
    """The websockets client with its default max_size (1 MiB) subscribes to everything: the
    connection stays open (no close 1009, message too big), every message is under 1 MiB, and
    the /scene messages hold run.mcap's /scene (4.5 MB): the same entities, the terrain's
    tiles and the route's pieces together the same triangles and points."""
    port, proc, out = live_run
    deadline = time.monotonic() + 120
    while True:
        try:
            ws = connect(f"ws://127.0.0.1:{port}", subprotocols=[SUBPROTOCOL], open_timeout=5)
            break
        except OSError:
            assert proc.poll() is None and time.monotonic() < deadline, stderr_tail(proc.stderr.read())
            time.sleep(0.05)
    channels, sizes, scene, n_vehicle = {}, [], [], 0
    with ws:
        t_end = time.monotonic() + 30
        while time.monotonic() < t_end and n_vehicle < 100:
            frame = ws.recv(timeout=10)        # ConnectionClosed (1009) fails the test
            if isinstance(frame, str):
                m = json.loads(frame)
                if m["op"] == "advertise":
                    channels.update({c["id"]: c["topic"] for c in m["channels"]})
                    ws.send(json.dumps({"op": "subscribe", "subscriptions": [
                        {"id": c["id"], "channelId": c["id"]} for c in m["channels"]]}))
                continue
            sizes.append(len(frame))
            if frame[0] == MESSAGE_DATA:
                topic = channels[int.from_bytes(frame[1:5], "little")]
                n_vehicle += topic == "/vehicle"
                if topic == "/scene":
                    scene.append(orjson.loads(frame[13:]))
    assert n_vehicle == 100 and max(sizes) < MIB
    (file_scene,) = read_log(out / "run.mcap", ["/scene"])["/scene"]      # its first chunk, written
    assert len(orjson.dumps(file_scene)) > 4 * MIB                          # as before: whole
    assert_same_scene([e for m in scene for e in m["entities"]], file_scene["entities"])


def _triangles(prims):
    """The triangles of triangle lists (rows of their 3 points' x, y, z), sorted."""
    rows = []
    for p in prims:
        pts = np.array([[q["x"], q["y"], q["z"]] for q in p["points"]])
        rows.append(pts[np.asarray(p["indices"], dtype=int)].reshape(-1, 9))
    t = np.concatenate(rows)
    return t[np.lexsort(t.T[::-1])]


def _segments(prims):
    """A line strip's segments (rows of their 2 points' x, y, z), sorted."""
    rows = []
    for p in prims:
        pts = np.array([[q["x"], q["y"], q["z"]] for q in p["points"]])
        rows.append(np.hstack([pts[:-1], pts[1:]]))
    s = np.concatenate(rows)
    return s[np.lexsort(s.T[::-1])]


def assert_same_scene(live, whole):
    """The live scene's entities (tiles ``terrain/k`` and pieces ``route/k`` where cut) are
    ``whole``'s: the others equal, the tiles' triangles (with their colours, node by node) and
    the pieces' segments those of the whole terrain and route."""
    by_id = {}
    for e in live:
        by_id.setdefault(e["id"], e)          # a latched scene may come twice
    base = lambda i: i.split("/")[0]
    assert {base(i) for i in by_id} == {e["id"] for e in whole}
    for e in whole:
        parts = [p for i, p in by_id.items() if base(i) == e["id"]]
        if e["id"] not in ("terrain", "route"):
            assert parts == [e]
            continue
        for p in parts:
            assert {k: v for k, v in p.items() if k not in ("id", "triangles", "lines")} == \
                {k: v for k, v in e.items() if k not in ("id", "triangles", "lines")}
        if e["id"] == "terrain":
            tri = [t for p in parts for t in p["triangles"]]
            assert np.array_equal(_triangles(tri), _triangles(e["triangles"]))
            colored = lambda ts: [dict(t, points=[dict(q, **c) for q, c in zip(t["points"], t["colors"])])
                                  for t in ts]
            rgb = lambda ts: {(q["x"], q["y"], q["r"], q["g"], q["b"], q["a"]) for t in colored(ts)
                              for q in t["points"]}
            assert rgb(tri) == rgb(e["triangles"])
        else:
            lines = [ln for p in parts for ln in p["lines"]]
            assert np.array_equal(_segments(lines), _segments(e["lines"]))
            assert all({k: v for k, v in ln.items() if k != "points"} ==
                       {k: v for k, v in e["lines"][0].items() if k != "points"} for ln in lines)


@pytest.fixture(scope="module")
def route_sim():
    from hemob_mj.engine.runner import make_simulation
    from hemob_mj.engine.sim import Protocol
    from hemob_mj.inputs.vehicle import load_vehicle
    from hemob_mj.physics.terrain import Terrain, load_scenario
    v = load_vehicle()
    return make_simulation("auto", v, Terrain(load_scenario(ROUTE), track=v.geometry.track), "conventional",
                           Protocol("speed", 8.0))


@pytest.mark.parametrize("max_bytes", [None, 8 * 1024])
@pytest.mark.slow
def test_the_live_scene_is_the_scene_in_messages_under_the_bound(route_sim, max_bytes):
    """fg.live_scene of the route example: every message under 1 MiB by default, at most
    ``max_bytes`` where given (a small bound cuts the tiles again and the route too), valid against Foxglove's SceneUpdate schema
    (those with the vehicle and route, and a terrain tile's), together :func:`fg.scene`'s
    entities."""
    import jsonschema
    whole = fg.scene(route_sim)
    parts = fg.live_scene(route_sim) if max_bytes is None else fg.live_scene(route_sim, max_bytes=max_bytes)
    assert len(whole) > 4 * MIB and max(map(len, parts)) <= (max_bytes or MIB - 1)
    msgs = [orjson.loads(p) for p in parts]
    schema = json.loads(fg.schema_text("/scene"))
    check = jsonschema.validators.validator_for(schema)(schema)
    for m in [m for m in msgs if any(not e["id"].startswith("terrain") for e in m["entities"])] + msgs[:1]:
        check.validate(m)
    ents = [e for m in msgs for e in m["entities"]]
    if max_bytes is not None:
        assert sum(e["id"].startswith("route/") for e in ents) > 1     # the route cut too
    assert_same_scene(ents, orjson.loads(whole)["entities"])


@pytest.mark.slow
def test_a_burst_of_subscribers_gets_the_latched_scene_once_each_not_once_a_subscriber():
    """The latched messages go to every subscriber of their topic (the SDK logs to one client
    only by a sink id, which its Python clients do not carry): ten viewers subscribing
    together get them once or twice each (one sending for the burst), not up to ten times
    each as with one sending a subscription."""
    import contextlib
    from hemob_mj.io.live import LATCH_WAIT, LiveView
    view = LiveView(port=0, rate=0.0)
    ch = view.channel("/scene", "foxglove.SceneUpdate", fg.schema_text("/scene"))
    view.start()
    with contextlib.ExitStack() as stack:
        stack.callback(view.stop)
        view.latch(ch, [b'{"deletions":[],"entities":[]}', b'{"deletions":[],"entities":[ ]}'], 0)
        clients = [stack.enter_context(connect(f"ws://127.0.0.1:{view.port}", subprotocols=[SUBPROTOCOL],
                                               open_timeout=5)) for _ in range(10)]
        ids = []
        for ws in clients:
            while (m := json.loads(ws.recv(timeout=5)))["op"] != "advertise":
                pass
            ids.append(m["channels"][0]["id"])
        for ws, cid in zip(clients, ids):
            ws.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": 1, "channelId": cid}]}))
        time.sleep(10 * LATCH_WAIT + 0.5)           # all sent by now
        got = []
        for ws in clients:
            n = 0
            with contextlib.suppress(TimeoutError):
                while True:
                    frame = ws.recv(timeout=0.05)
                    n += isinstance(frame, bytes) and frame[0] == MESSAGE_DATA
            got.append(n)
    assert all(n in (2, 4) for n in got), got          # both messages, once or twice
    assert sum(n == 2 for n in got) >= len(got) // 2, got
