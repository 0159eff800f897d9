"""Interrupted runs (docs/reference/commands.md, exit codes)."""
from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from mcap.reader import make_reader

from hemob_mj.apps.cli import main
from hemob_mj.io.log import FLUSH_PERIOD, McapLog, read_log

pytestmark = pytest.mark.slow      # runs in subprocesses, stopped by signals


def start_run(tmp_path: Path, name: str):
    out = tmp_path / name
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    p = subprocess.Popen([sys.executable, "-m", "hemob_mj", "simulate", "--driveline", "non-optimized",
                          "--terrain", "soil", "--duration", "600", "--quiet", "--out", str(out)],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=tmp_path, env=env)
    # wait until the run has handed at least 1.5 s of simulated time to the file
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        if (out / "run.mcap").exists():
            msgs, _ = read_log(out / "run.mcap", topics=["/vehicle"], with_status=True)
            if len(msgs.get("/vehicle", [])) >= 150:
                return p, out
        if p.poll() is not None:
            break
        time.sleep(0.2)
    p.kill()
    raise AssertionError(f"the run did not start: {p.communicate()}")


@pytest.mark.parametrize("sig,code", [(signal.SIGTERM, 143), (signal.SIGINT, 130)])
def test_sigterm_and_sigint_finish_the_log(tmp_path, sig, code):
    p, out = start_run(tmp_path, sig.name)
    p.send_signal(sig)
    _, err = p.communicate(timeout=60)
    assert p.returncode == code, err
    line = err.strip().splitlines()
    assert len(line) == 1 and f"stopped by {sig.name} at t = " in line[0]
    t_stop = float(line[0].split("t = ")[1].split(" s")[0])
    with open(out / "run.mcap", "rb") as fh:            # finished: footer and index, any reader
        summary = make_reader(fh).get_summary()
    assert summary is not None and summary.statistics.message_count > 0
    log, complete = read_log(out / "run.mcap", with_status=True)
    assert complete
    assert abs(log["/vehicle"][-1]["t"] - t_stop) <= 0.011   # logged up to the stop
    assert not (out / "summary.json").exists()
    assert not (tmp_path / "MUJOCO_LOG.TXT").exists()


def test_sigkill_leaves_every_complete_chunk_readable(tmp_path):
    p, out = start_run(tmp_path, "kill")
    time.sleep(1.0)
    p.kill()
    p.communicate(timeout=30)
    assert p.returncode == -signal.SIGKILL
    from mcap.exceptions import McapError
    with open(out / "run.mcap", "rb") as fh, pytest.raises((McapError, OSError, ValueError, EOFError)):
        # no footer: the seeking reader fails
        list(make_reader(fh).iter_messages())
    log, complete = read_log(out / "run.mcap", with_status=True)
    assert not complete
    t = [m["t"] for m in log["/vehicle"]]
    assert len(t) >= 150 and t == sorted(t)
    assert len(log["/wheels"]) >= len(t) - 1 and len(log["/driveline"]) >= len(t) - 1
    assert main(["plot", str(out), "--quiet"]) == 0 and (out / "quicklook.png").stat().st_size > 0


def test_an_unfinished_log_loses_at_most_one_flush_period(tmp_path):
    """What SIGKILL leaves is what the writer handed to the OS: copy the file while it is
    still being written, at several instants, and read the copy."""
    assert FLUSH_PERIOD <= 1.0
    path = tmp_path / "live.mcap"
    log = McapLog(path)
    dt = 0.01
    for i in range(1, 400):
        t = i * dt
        log.write("/vehicle", t, {"t": t})
        if i % 37 == 0:
            snap = tmp_path / f"snap{i}.mcap"
            shutil.copyfile(path, snap)
            got = read_log(snap)
            last = got["/vehicle"][-1]["t"] if got else 0.0
            assert t - last <= FLUSH_PERIOD + dt + 1e-9, (t, last)
    log.close()
    assert len(read_log(path)["/vehicle"]) == 399


def test_mujoco_warnings_go_to_the_run_folder_not_the_working_directory(tmp_path, monkeypatch, capsys):
    from hemob_mj.inputs.vehicle import default_path
    monkeypatch.chdir(tmp_path)
    text = default_path().read_text()
    for key, val in (("timestep", "0.1"), ("control_period", "0.1"), ("log_period", "0.1")):
        text = "\n".join(f"{key} = {val}" if ln.startswith(f"{key} =") else ln for ln in text.splitlines())
    (tmp_path / "unstable.toml").write_text(text)
    rc = main(["simulate", "--driveline", "conventional", "--terrain", "soil", "--duration", "5", "--quiet",
               "--vehicle", "unstable.toml", "--out", "div"])
    assert rc == 3 and "diverged" in capsys.readouterr().err
    assert not (tmp_path / "MUJOCO_LOG.TXT").exists()
    assert "unstable" in (tmp_path / "div" / "MUJOCO_LOG.TXT").read_text()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["div", "unstable.toml"]
