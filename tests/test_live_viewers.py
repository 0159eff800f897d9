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

import pytest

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
