"""Quick-look figure of one run, read back from its run.mcap (``hemob plot RUN_DIR``)."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from hemob_mj.io.log import read_log

WHEELS = ("FL", "FR", "RL", "RR")


def route_points(scene_msgs) -> np.ndarray | None:
    """The route's (x, y) points from a run's /scene (its ``route`` line entity, world frame),
    or None for a run on the default line y = 0."""
    for msg in scene_msgs or ():
        for ent in msg.get("entities", ()):
            if ent.get("id") == "route" and ent.get("lines"):
                pts = ent["lines"][0]["points"]
                return np.array([[p["x"], p["y"]] for p in pts], float)
    return None


def plot_run(run_dir: Path, out: Path | None = None) -> Path:
    """quicklook.png: the path driven over the plan (x–y, the route's or the line y = 0) on
    top, then against time the speed, η_vmp, the slips, WMI and VMI, the lateral error e_y
    and u_HE-PTU."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    log = read_log(Path(run_dir) / "run.mcap", topics=["/vehicle", "/wheels", "/driveline", "/scene"])
    veh, whl, drv = log["/vehicle"], log["/wheels"], log["/driveline"]
    t = np.array([m["t"] for m in veh])
    col = lambda msgs, k: np.array([m[k] if m.get(k) is not None else np.nan for m in msgs], dtype=float)
    name = drv[0]["driveline"] if drv else "?"
    route = route_points(log.get("/scene"))
    fig = plt.figure(figsize=(9, 15))
    gs = fig.add_gridspec(7, 1, height_ratios=[1.7, 1, 1, 1, 1, 1, 1])
    top = fig.add_subplot(gs[0])
    axs = [fig.add_subplot(gs[1])]
    axs += [fig.add_subplot(gs[i], sharex=axs[0]) for i in range(2, 7)]
    x, y = col(veh, "x"), col(veh, "y")
    if route is not None:
        top.plot(route[:, 0], route[:, 1], "-", color="0.55", lw=2.5, label="route (planned)")
        top.plot(route[-1, 0], route[-1, 1], "s", mfc="none", mec="0.4", ms=8, label="route's end")
    else:
        top.axhline(0.0, color="0.55", lw=2.5, label="line y = 0 (planned)")
    top.plot(x, y, "-", color="tab:red", lw=1.2, label="chassis path (driven)")
    top.plot(x[:1], y[:1], "o", color="tab:red", ms=5, label="start")
    top.set_xlabel("x (m)")
    top.set_ylabel("y (m)")
    top.set_aspect("equal", adjustable="datalim")
    top.legend(fontsize=8, loc="best")
    axs[0].plot(t, col(veh, "v_x"), label="$V_x$")
    axs[0].plot(t, col(veh, "v_a_star"), "--", label="$V_{a*}$")
    axs[0].set_ylabel("speed (m/s)")
    eta = col(veh, "eta_vmp")
    axs[1].plot(t, np.where(t < 1.0, np.nan, eta), color="tab:green")
    axs[1].set_ylabel(r"$\eta_{vmp}$ (–)")
    if np.nanmax(np.where(t < 1.0, np.nan, eta), initial=0.0) > 1.0:
        axs[1].axhline(1.0, color="0.4", lw=0.8, ls=":")
        axs[1].text(0.01, 0.04, "above 1: V_x/V_a* is a ratio of speeds, not an efficiency (u < 1 gears the front faster)",
                    transform=axs[1].transAxes, fontsize=7, color="0.3",
                    bbox={"facecolor": "white", "edgecolor": "none", "alpha": 0.8, "pad": 1})
    s = col(whl, "slip")
    w = col(whl, "wmi")
    for j, n in enumerate(WHEELS):
        axs[2].plot(t, s[:, j], lw=0.8, label=n)
        axs[3].plot(t, w[:, j], lw=0.8, label=n)
    axs[3].plot(t, col(veh, "vmi"), color="k", lw=1.2, label="VMI")
    axs[2].set_ylabel("slip $s_\\delta$ (–)")
    axs[2].axhline(0.0, color="0.4", lw=0.8, ls=":")
    if (s < 0).any():
        axs[2].text(0.01, 0.04, "below 0: the wheel brakes (turns slower than the ground passes)",
                    transform=axs[2].transAxes, fontsize=7, color="0.3",
                    bbox={"facecolor": "white", "edgecolor": "none", "alpha": 0.8, "pad": 1})
    axs[3].set_ylabel("WMI, VMI (–)")
    axs[3].set_ylim(-0.02, 1.02)
    axs[4].plot(t, col(veh, "e_y"), color="tab:purple")
    axs[4].axhline(0.0, color="0.5", lw=0.8)
    axs[4].set_ylabel("lateral error $e_y$ (m)" + ("" if route is not None else ", = y"))
    u = np.array([m["u_hept"] if m["u_hept"] is not None else np.nan for m in drv], float)
    uc = np.array([m["u_hept_cmd"] if m["u_hept_cmd"] is not None else np.nan for m in drv], float)
    if np.isfinite(u).any():
        from hemob_mj.engine.task import U_MEASURED_MIN_SPEED, u_measured_mask
        moving = u_measured_mask(col(veh, "v_x"))       # a gear ratio only where the vehicle moves
        axs[5].plot(t, np.where(moving, u, np.nan), label=f"measured (V_x ≥ {U_MEASURED_MIN_SPEED:g} m/s)")
        axs[5].plot(t, uc, "--", label="commanded")
        axs[5].legend(fontsize=8)
    else:
        axs[5].text(0.5, 0.5, f"{name}: no HE-PTU", ha="center", va="center",
                    transform=axs[5].transAxes)
    axs[5].set_ylabel("$u_{HE-PTU}$ (–)")
    axs[5].set_xlabel("time (s)")
    for ax in (top, *axs):
        ax.grid(alpha=0.3)
    axs[0].legend(fontsize=8)
    axs[2].legend(fontsize=8, ncol=4)
    axs[3].legend(fontsize=8, ncol=5)
    fig.suptitle(f"{Path(run_dir).name}: {name}")
    fig.tight_layout()
    out = out or Path(run_dir) / "quicklook.png"
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out
