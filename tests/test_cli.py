"""The command line: exit codes, the log and summary contract, determinism."""
import json
import subprocess
import sys

import pytest

from hemob_mj.apps.cli import main
from hemob_mj.io.log import SCHEMAS, read_log
from hemob_mj.inputs.vehicle import default_path

SUMMARY_KEYS = {"driveline", "terrain", "seed", "duration", "distance", "mean_v_x", "mean_eta_vmp",
                "min_wmi", "min_vmi", "mean_vmi", "energy_in", "energy_brake", "immobilized",
                "wall_time", "steps_per_second", "hemob_version"}


def simulate(tmp_path, name, *extra):
    out = tmp_path / name
    rc = main(["simulate", "--quiet", "--out", str(out), *extra])
    return rc, out


def test_simulate_writes_the_contract(tmp_path):
    rc, out = simulate(tmp_path, "a", "--driveline", "non-optimized", "--terrain", "meadow",
                       "--duration", "2", "--seed", "3")
    assert rc == 0
    s = json.loads((out / "summary.json").read_text())
    assert set(s) >= SUMMARY_KEYS
    assert s["driveline"] == "non-optimized" and s["terrain"] == "meadow" and s["seed"] == 3
    assert s["duration"] == pytest.approx(2.0, abs=0.011)
    log = read_log(out / "run.mcap")
    assert set(log) >= {"/vehicle", "/wheels", "/driveline"}
    for topic, (name, schema) in SCHEMAS.items():
        msgs = log[topic]
        assert len(msgs) >= 100 * 2 - 1                     # ≥ 100 Hz
        assert set(msgs[-1]) >= set(schema["properties"])
    assert len(log["/wheels"][-1]["wmi"]) == 4 and len(log["/driveline"][-1]["m_h"]) == 2
    assert log["/driveline"][-1]["u_hept"] == pytest.approx(1.0, abs=0.05)
    ts = [m["t"] for m in log["/vehicle"]]
    assert ts == sorted(ts)


def test_same_seed_same_log_bit_for_bit(tmp_path):
    outs = []
    for name in ("r1", "r2"):
        rc, out = simulate(tmp_path, name, "--driveline", "conventional", "--terrain", "soil",
                           "--duration", "1.5", "--seed", "5")
        assert rc == 0
        outs.append(read_log(out / "run.mcap"))
    assert outs[0] == outs[1]
    rc, out = simulate(tmp_path, "r3", "--driveline", "conventional", "--terrain", "soil",
                       "--duration", "1.5", "--seed", "6")
    assert read_log(out / "run.mcap")["/wheels"] != outs[0]["/wheels"]


@pytest.mark.parametrize("args,field", [
    (["--driveline", "hybrid", "--terrain", "soil"], "--driveline"),
    (["--driveline", "optimized", "--terrain", "soil", "--power", "2e6"], "--power"),
    (["--driveline", "conventional", "--terrain", "mud"], "--terrain"),
    (["--driveline", "conventional", "--terrain", "soil", "--duration", "-1"], "--duration"),
    (["--driveline", "conventional", "--terrain", "soil", "--speed", "99"], "--speed"),
    (["--driveline", "conventional", "--terrain", "soil", "--power", "0"], "--power"),
    (["--driveline", "conventional", "--terrain", "soil", "--seed", "x"], "--seed"),
    (["--driveline", "conventional", "--terrain", "BAD.toml"], "resolution"),
    (["--driveline", "conventional", "--terrain", "missing.toml"], "terrain"),
])
def test_bad_input_exits_2_with_one_line(tmp_path, capsys, args, field):
    (tmp_path / "BAD.toml").write_text('name = "b"\nresolution = 5.0\n')
    args = [a.replace("BAD.toml", str(tmp_path / "BAD.toml")).replace(
        "missing.toml", str(tmp_path / "missing.toml")) for a in args]
    rc, out = simulate(tmp_path, "bad", *args)
    err = capsys.readouterr().err.strip()
    assert rc == 2
    assert field in err and len(err.splitlines()) == 1 and "Traceback" not in err
    assert not (out / "summary.json").exists()


def test_diverging_run_exits_3_and_keeps_a_readable_log(tmp_path, capsys):
    # a 0.1 s step is far beyond the tire's radial mode (≈ 15 Hz): explicit force laws blow up
    text = default_path().read_text()
    for key, val in (("timestep", "0.1"), ("control_period", "0.1"), ("log_period", "0.1")):
        text = "\n".join(f"{key} = {val}" if ln.startswith(f"{key} =") else ln
                         for ln in text.splitlines())
    veh = tmp_path / "unstable.toml"
    veh.write_text(text)
    rc, out = simulate(tmp_path, "div", "--driveline", "conventional", "--terrain", "soil",
                       "--duration", "5", "--vehicle", str(veh))
    err = capsys.readouterr().err
    assert rc == 3 and "diverged at t = " in err
    t_div = float(err.split("t = ")[1].split(" s")[0])
    assert 0 < t_div < 5
    log = read_log(out / "run.mcap")                       # finished, indexed, readable
    assert 0 < log["/vehicle"][-1]["t"] <= t_div
    assert not (out / "summary.json").exists()             # no summary passed off as complete


def test_module_entry_point_and_version():
    r = subprocess.run([sys.executable, "-m", "hemob_mj", "--version"], capture_output=True, text=True, check=False)
    assert r.returncode == 0 and r.stdout.startswith("hemob ")
    r = subprocess.run([sys.executable, "-m", "hemob_mj", "simulate"], capture_output=True, text=True, check=False)
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1


@pytest.mark.slow
def test_compare_end_to_end_tiny(tmp_path, capsys):
    out = tmp_path / "cmp"
    rc = main(["compare", "--quiet", "--duration", "1.5", "--terrains", "soil,asphalt",
               "--adaptive", "--jobs", "2", "--out", str(out)])
    assert rc == 0
    for f in ("summary.csv", "report.md", "fig2_friction.png", "fig3_eta_vmp.png",
              "fig4_velocity.png", "fig5_wmi_vmi.png"):
        assert (out / f).stat().st_size > 0, f
    import csv
    import math
    with open(out / "summary.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 2 * 4 and {r["protocol"] for r in rows} == {"speed"}
    assert {r["driveline"] for r in rows} == {"optimized", "conventional", "non-optimized", "adaptive"}
    for r in rows:
        for k in ("mean_v_x", "mean_eta_vmp", "min_wmi", "energy_in", "distance"):
            assert math.isfinite(float(r[k]))
        assert (out / f"{r['driveline']}-{r['terrain']}-0" / "run.mcap").exists()
    rep = (out / "report.md").read_text()
    assert "| claim | verdict | measured |" in rep and "optimized V_x highest" in rep
    rc = main(["compare", "--quiet", "--terrains", "soil,ice", "--out", str(out)])
    assert rc == 2 and "--terrains" in capsys.readouterr().err


def test_immobilized_on_a_slippery_grade(tmp_path):
    sc = tmp_path / "ice.toml"
    sc.write_text('name = "ice-grade"\nbase = "soil"\nlength = 100\ngrade = 0.25\nroughness = false\n'
                  'variation = false\n[[segment]]\ntrack = "both"\nx0 = 9.0\nx1 = 100.0\nmu_px = 0.1\n')
    rc, out = simulate(tmp_path, "ice", "--driveline", "conventional", "--terrain", str(sc),
                       "--duration", "8")
    assert rc == 0
    s = json.loads((out / "summary.json").read_text())
    assert s["immobilized"] is True and s["min_wmi"] == pytest.approx(0.0, abs=1e-6)
    rc, out = simulate(tmp_path, "ok", "--driveline", "conventional", "--terrain", "asphalt",
                       "--duration", "4")
    assert json.loads((out / "summary.json").read_text())["immobilized"] is False


@pytest.mark.parametrize("edit,field", [("stiffness = 7.0e4", "suspension.stiffness"),
                                        ("u_fd = 5.0", "driveline.u_fd")])
def test_bad_vehicle_description_exits_2(tmp_path, capsys, edit, field):
    key = edit.split(" = ")[0]
    text = "\n".join(f"{key} = -1.0" if ln.startswith(edit) else ln
                     for ln in default_path().read_text().splitlines())
    veh = tmp_path / "bad.toml"
    veh.write_text(text)
    rc, _ = simulate(tmp_path, "v", "--driveline", "conventional", "--terrain", "soil",
                     "--vehicle", str(veh))
    err = capsys.readouterr().err.strip()
    assert rc == 2 and field in err and len(err.splitlines()) == 1


def test_compare_names_the_driveline_given_twice(capsys):
    from hemob_mj.apps.cli import main
    rc = main(["compare", "--drivelines", "optimized,conventional,optimized", "--check"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and err == "--drivelines: 'optimized' is given twice"
