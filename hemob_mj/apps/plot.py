"""Quick-look figure of one run, read back from its run.mcap (``hemob plot RUN_DIR``)."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from hemob_mj.io.log import read_log

WHEELS = ("FL", "FR", "RL", "RR")


def plot_run(run_dir: Path, out: Path | None = None) -> Path:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    log = read_log(Path(run_dir) / "run.mcap", topics=["/vehicle", "/wheels", "/driveline"])
    veh, whl, drv = log["/vehicle"], log["/wheels"], log["/driveline"]
    t = np.array([m["t"] for m in veh])
    col = lambda msgs, k: np.array([m[k] for m in msgs], dtype=float)
    name = drv[0]["driveline"] if drv else "?"
    fig, axs = plt.subplots(5, 1, figsize=(9, 11), sharex=True)
    axs[0].plot(t, col(veh, "v_x"), label="$V_x$")
    axs[0].plot(t, col(veh, "v_a_star"), "--", label="$V_{a*}$")
    axs[0].set_ylabel("speed (m/s)")
    eta = col(veh, "eta_vmp")
    axs[1].plot(t, np.where(t < 1.0, np.nan, eta), color="tab:green")
    axs[1].set_ylabel(r"$\eta_{vmp}$ (–)")
    s = col(whl, "slip")
    w = col(whl, "wmi")
    for j, n in enumerate(WHEELS):
        axs[2].plot(t, s[:, j], lw=0.8, label=n)
        axs[3].plot(t, w[:, j], lw=0.8, label=n)
    axs[3].plot(t, col(veh, "vmi"), color="k", lw=1.2, label="VMI")
    axs[2].set_ylabel("slip $s_\\delta$ (–)")
    axs[3].set_ylabel("WMI, VMI (–)")
    axs[3].set_ylim(-0.02, 1.02)
    u = np.array([m["u_hept"] if m["u_hept"] is not None else np.nan for m in drv], float)
    uc = np.array([m["u_hept_cmd"] if m["u_hept_cmd"] is not None else np.nan for m in drv], float)
    if np.isfinite(u).any():
        from hemob_mj.engine.task import U_MEASURED_MIN_SPEED, u_measured_mask
        moving = u_measured_mask(col(veh, "v_x"))       # a gear ratio only where the vehicle moves
        axs[4].plot(t, np.where(moving, u, np.nan), label=f"measured (V_x ≥ {U_MEASURED_MIN_SPEED:g} m/s)")
        axs[4].plot(t, uc, "--", label="commanded")
        axs[4].legend(fontsize=8)
    else:
        axs[4].text(0.5, 0.5, f"{name}: no HE-PTU", ha="center", va="center",
                    transform=axs[4].transAxes)
    axs[4].set_ylabel("$u_{HE-PTU}$ (–)")
    axs[4].set_xlabel("time (s)")
    for ax in axs:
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
