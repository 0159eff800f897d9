"""``hemob simulate --live`` (docs/reference/commands.md, live view): the Foxglove SDK's WebSocket server
advertises every channel of run.mcap and streams its messages as they are logged, paced to
--rate; the log is still written. A WebSocket client (``websockets``) speaks the Foxglove
WebSocket protocol to it over loopback only."""
from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import time

import pytest

from hemob_mj.apps.cli import main
from hemob_mj.io.log import read_log

websockets = pytest.importorskip("websockets")
from websockets.sync.client import connect  # noqa: E402

SUBPROTOCOL = "foxglove.sdk.v1"        # the SDK's server's (foxglove/tests/test_server.py)
TOPICS = {"/vehicle", "/wheels", "/driveline", "/adaptive", "/tf", "/scene"}
MESSAGE_DATA = 0x01                     # binary opcode: subscription id, log time, payload


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _connect(port, proc, deadline):
    while time.monotonic() < deadline:
        try:
            return connect(f"ws://127.0.0.1:{port}", subprotocols=[SUBPROTOCOL], open_timeout=5)
        except OSError:
            if proc.poll() is not None:
                raise AssertionError(f"the run ended before serving: {proc.communicate()}") from None
            time.sleep(0.1)
    raise AssertionError("no live view to connect to")


def _listen(ws, deadline):
    """Subscribe to every channel advertised; (channels by id, [(topic, log time, payload, wall)])."""
    channels, got = {}, []
    while time.monotonic() < deadline:
        try:
            frame = ws.recv(timeout=20)
        except (TimeoutError, websockets.exceptions.ConnectionClosed):
            break
        if isinstance(frame, str):
            m = json.loads(frame)
            if m["op"] == "advertise":
                channels.update({c["id"]: c for c in m["channels"]})
                ws.send(json.dumps({"op": "subscribe", "subscriptions": [
                    {"id": c["id"], "channelId": c["id"]} for c in m["channels"]]}))
        elif frame[0] == MESSAGE_DATA:
            sub = int.from_bytes(frame[1:5], "little")
            got.append((channels[sub]["topic"], int.from_bytes(frame[5:13], "little"), frame[13:],
                        time.monotonic()))
    return channels, got


def _wait_for_rows(out, proc, deadline, n):
    """Until run.mcap holds ``n`` /vehicle messages (the run is under way)."""
    logged = lambda: len(read_log(out / "run.mcap", ["/vehicle"]).get("/vehicle", ()))
    while time.monotonic() < deadline and proc.poll() is None:
        if (out / "run.mcap").exists() and logged() >= n:
            return
        time.sleep(0.05)
    err = proc.stderr.read() if proc.poll() is not None else ""
    raise AssertionError(f"the run did not get under way: {proc.poll()}: {err[:3000]}")


@pytest.mark.slow
def test_a_live_run_advertises_every_channel_and_streams_its_messages_at_its_rate(tmp_path):
    """A viewer connecting while the run is under way (0.5 s of it logged) is advertised every
    channel, gets the scene logged at t = 0 (latched) and the messages from then on."""
    port, out = free_port(), tmp_path / "run"
    proc = subprocess.Popen(
        [sys.executable, "-m", "hemob_mj", "simulate", "--driveline", "adaptive", "--terrain", "asphalt",
         "--duration", "4", "--quiet", "--live", "--port", str(port), "--rate", "2", "--out", str(out)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=tmp_path,
        env=dict(os.environ, PYTHONUNBUFFERED="1"))
    try:
        deadline = time.monotonic() + 180
        _wait_for_rows(out, proc, deadline, 50)
        # the older subprotocol (@foxglove/ws-protocol 0.8's SUPPORTED_SUBPROTOCOL) is refused,
        # as docs/reference/commands.md says: a client must offer foxglove.sdk.v1
        from websockets.exceptions import InvalidStatus
        with pytest.raises(InvalidStatus):
            connect(f"ws://127.0.0.1:{port}", subprotocols=["foxglove.websocket.v1"], open_timeout=5)
        with _connect(port, proc, deadline) as ws:
            assert ws.subprotocol == SUBPROTOCOL
            channels, got = _listen(ws, deadline)
        _, err = proc.communicate(timeout=60)
    finally:
        proc.kill()
    assert proc.returncode == 0, err
    by_topic = {c["topic"]: c for c in channels.values()}
    assert set(by_topic) == TOPICS
    kinds = {tp: (c["schemaName"], c["encoding"]) for tp, c in by_topic.items()}
    assert kinds["/vehicle"] == ("hemob.VehicleState", "json")
    assert kinds["/tf"] == ("foxglove.FrameTransforms", "json")
    assert kinds["/scene"] == ("foxglove.SceneUpdate", "json")
    log = read_log(out / "run.mcap")                # the log is still written, whole
    assert len(log["/vehicle"]) == 400 and set(log) == TOPICS
    veh = [(ns, json.loads(p), wall) for topic, ns, p, wall in got if topic == "/vehicle"]
    assert len(veh) > 100 and {tp for tp, *_ in got} == TOPICS
    assert veh[0][0] >= 0.5e9                        # connected late ...
    # ... and still given the scene, in messages under 1 MiB (the terrain in tiles,
    # test_live_viewers.py: together run.mcap's)
    scene = [json.loads(p) for tp, _, p, _ in got if tp == "/scene"]
    ids = {e["id"] for m in scene for e in m["entities"]}
    assert {"chassis", "tire_FL", "tire_FR", "tire_RL", "tire_RR"} <= ids
    assert any(i.split("/")[0] == "terrain" for i in ids)
    assert max(len(p) for tp, _, p, _ in got if tp == "/scene") < 2**20
    # the streamed messages are the logged ones, stamped with simulation time
    logged = {round(m["t"] * 1e9): m for m in log["/vehicle"]}
    assert all(logged[ns] == m for ns, m, _ in veh)
    # paced at --rate 2: simulated time advances twice as fast as the wall clock (give or take
    # the 0.5 s block a writer thread may run ahead by)
    sim_span = (veh[-1][0] - veh[0][0]) / 1e9
    wall_span = veh[-1][2] - veh[0][2]
    assert sim_span > 1.0 and 0.5 * sim_span / 2 - 0.3 <= wall_span <= sim_span / 2 + 2.0


def test_a_port_in_use_is_bad_input_naming_port(tmp_path, capsys):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        rc = main(["simulate", "--driveline", "conventional", "--terrain", "asphalt", "--duration", "1",
                   "--quiet", "--live", "--port", str(port), "--out", str(tmp_path / "run")])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and err.startswith("--port") and len(err.splitlines()) == 1 and "Traceback" not in err
    assert not (tmp_path / "run" / "run.mcap").exists()


def test_live_options_need_live(tmp_path, capsys):
    rc = main(["simulate", "--driveline", "conventional", "--terrain", "asphalt", "--rate", "3",
               "--out", str(tmp_path / "run")])
    assert rc == 2 and "--rate" in capsys.readouterr().err
    rc = main(["simulate", "--driveline", "conventional", "--terrain", "asphalt", "--live", "--rate", "-1",
               "--out", str(tmp_path / "run")])
    assert rc == 2 and "--rate" in capsys.readouterr().err


@pytest.mark.slow
def test_sigint_stops_a_paced_live_run_at_once_with_the_log_finished(tmp_path):
    """A live run paced at real time is ahead of its stream by the blocks in flight: SIGINT
    stops it as any run (130, the log finished), without streaming them at pace first."""
    import signal
    port, out = free_port(), tmp_path / "run"
    proc = subprocess.Popen(
        [sys.executable, "-m", "hemob_mj", "simulate", "--driveline", "non-optimized", "--terrain", "soil",
         "--duration", "600", "--quiet", "--live", "--port", str(port), "--out", str(out)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=tmp_path)
    try:
        deadline = time.monotonic() + 180
        _wait_for_rows(out, proc, time.monotonic() + 180, 100)
        t_seen = read_log(out / "run.mcap", ["/vehicle"])["/vehicle"][-1]["t"]   # streamed by now
        proc.send_signal(signal.SIGINT)
        t0 = time.monotonic()
        _, err = proc.communicate(timeout=60)
        waited = time.monotonic() - t0
    finally:
        proc.kill()
    assert proc.returncode == 130, err
    assert "stopped by SIGINT" in err and waited < 3.0
    log, complete = read_log(out / "run.mcap", with_status=True)
    assert complete and len(log["/vehicle"]) >= 100 and not (out / "summary.json").exists()
    # the stepping runs ahead of the paced stream by the blocks in flight (runner.LIVE_BUFFERS:
    # the one being streamed and the one being filled, 0.5 s each) and the file by a flush
    # period more, not by the 4 s of eight buffers: the stop's time is near what was streamed
    import re
    t_stop = float(re.search(r"t = ([0-9.]+) s", err).group(1))
    assert t_stop - t_seen <= 2 * 0.5 + 0.5 + 0.1, (t_stop, t_seen)
