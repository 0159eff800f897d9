"""A word beside the numbers that stop a reviewer, where they appear (the console of
``simulate`` and ``compare``, the study's report.md): η_vmp above 1, an axle braking while
the other drives, a whole-run minimum WMI of 0 (which wheel, when, why).

Each note is read from the run's summary and its logged rows (``h``: a History or the
study's series, columns ``t``, ``x``, ``w_wmi`` and, where present, ``w_slip``, ``w_r_z``,
``w_f_x``, ``w_mu_px``, ``u_hept``), and is said only where the number is there."""
from __future__ import annotations

import math

import numpy as np

WHEELS = ("FL", "FR", "RL", "RR")
OFF_GROUND = 0.02          # R_z below 2 % of the wheel's median load: the wheel is off the ground
LOW_MU = 0.7               # μ_px below 70 % of the wheel's median: a low-friction spot
WMI_ZERO = 0.0005          # a minimum WMI that prints as 0.000
LAUNCH_S = 0.5             # s: a minimum this early is the vehicle's setting down


def _col(h, key):
    try:
        v = h[key]
    except (KeyError, TypeError):
        return None
    if v is None:
        return None
    a = np.asarray(v, dtype=float)
    return a if a.size and np.isfinite(a).any() else None


def _pct(s: float) -> str:
    return f"{100 * s:+.1f} %".replace("-", "−")


def eta_note(s: dict, h) -> str | None:
    """Where the mean η_vmp is above 1: what it is (a ratio of speeds, Eq. 23), and the
    gearing that takes it there."""
    eta = s.get("mean_eta_vmp")
    if eta is None or not math.isfinite(eta) or eta <= 1.0:
        return None
    u = _col(h, "u_hept")
    text = (f"η_vmp {eta:.4f} is above 1: it is V_x/V_a* (Eq. 23), V_a* the speed the wheels give "
            "at the conventional ratio (u = 1, Eq. 22), not an efficiency")
    t = _col(h, "t")
    if u is not None and t is not None:
        um = float(np.nanmean(u[t >= s.get("window_from", 0.0)]))
        if um < 1.0:
            text += (f"; u_HE-PTU {um:.3f} gears the front {100 * (1 / um - 1):.1f} % faster than the rear, "
                     "so V_x can exceed V_a* by gearing alone")
    return text + (f". Read it beside the energy per km ({s['energy_per_km'] / 1e6:.3f} MJ/km)"
                   if s.get("energy_per_km") else "") + "."


def braking_note(s: dict, h) -> str | None:
    """Where one axle's mean slip is negative (its wheels braking: V_t < V_x) while the
    other's is positive (driving): the power that circulates between them."""
    slip, t = _col(h, "w_slip"), _col(h, "t")
    if slip is None or t is None or slip.ndim != 2:
        return None
    sel = t >= s.get("window_from", 0.0)
    if not sel.any():
        return None
    m = np.nanmean(slip[sel], axis=0)
    front, rear = m[:2], m[2:]
    if (front > 0).all() and (rear < 0).all():
        drive, brake, dn, bn = front, rear, ("FL", "FR"), ("RL", "RR")
    elif (rear > 0).all() and (front < 0).all():
        drive, brake, dn, bn = rear, front, ("RL", "RR"), ("FL", "FR")
    else:
        return None
    words = lambda names, vals: ", ".join(f"{n} {_pct(v)}" for n, v in zip(names, vals))
    return (f"the {'front' if dn[0] == 'FL' else 'rear'} wheels drive (mean slip {words(dn, drive)}) while the "
            f"{'rear' if bn[0] == 'RL' else 'front'} wheels brake ({words(bn, brake)}: turning slower than the ground "
            "passes): the axle geared faster pushes the other along, and power circulates from the braking "
            "axle through the driveline back to the driving one, a loss the energy per km carries.")


def min_wmi_at(h, t_from: float = 0.0) -> dict | None:
    """Where the logged rows' lowest WMI is (the rows from ``t_from``): the wheel, the row's
    t and x, and why (``off the ground``: R_z under OFF_GROUND of its median, WMI 0 by
    definition, with how long it stayed off; else ``at its whole grip``: |F_x| = μ_px·R_z,
    with μ_px there and the wheel's median)."""
    w, t = _col(h, "w_wmi"), _col(h, "t")
    if w is None or t is None or w.ndim != 2 or not (t >= t_from).any():
        return None
    ww = np.where((t >= t_from)[:, None] & np.isfinite(w), w, np.inf)
    i, j = np.unravel_index(int(np.argmin(ww)), w.shape)
    x = _col(h, "x")
    v = _col(h, "v_x")
    out = {"wheel": WHEELS[j], "t": float(t[i]), "x": float(x[i]) if x is not None else math.nan,
           "wmi": float(w[i, j]), "v_x": float(v[i]) if v is not None else math.nan}
    rz, fx, mu, slip = (_col(h, k) for k in ("w_r_z", "w_f_x", "w_mu_px", "w_slip"))
    if rz is not None:
        med = float(np.nanmedian(rz[:, j]))
        off = rz[:, j] < OFF_GROUND * med
        out["r_z"], out["r_z_median"] = float(rz[i, j]), med
        out["why"] = "off the ground" if off[i] else "at its whole grip"
        if off[i]:                       # the rows this wheel stays off the ground about row i
            a, b = i, i
            while a > 0 and off[a - 1]:
                a -= 1
            while b + 1 < len(t) and off[b + 1]:
                b += 1
            dt = float(np.median(np.diff(t))) if len(t) > 1 else 0.0
            out["off_for"] = float(t[b] - t[a]) + dt
        sel = t >= t_from
        out["off_rows_time"] = float(np.sum((rz[sel] < OFF_GROUND * np.nanmedian(rz, axis=0)).any(axis=1))
                                     * (float(np.median(np.diff(t))) if len(t) > 1 else 0.0))
    if fx is not None:
        out["f_x"] = float(fx[i, j])
    if mu is not None:
        out["mu_px"], out["mu_px_median"] = float(mu[i, j]), float(np.nanmedian(mu[:, j]))
    if slip is not None:
        out["slip"] = float(slip[i, j])
    return out


def _why(at: dict) -> str:
    why = at.get("why")
    if why == "off the ground":
        text = (f"off the ground (R_z {at['r_z']:.0f} N, its median {at['r_z_median']:.0f} N), and an unloaded "
                "wheel's WMI is 0 by definition (Eq. 18: no traction margin)")
        if at["t"] <= LAUNCH_S:
            return text + ": the vehicle is set down on the terrain's relief and this wheel touches it last"
        return text + (f": the wheel hopped for {at['off_for']:.2f} s over the terrain's relief at "
                       f"V_x {at['v_x']:.1f} m/s" if "off_for" in at else "")
    if why == "at its whole grip":
        text = "its traction used its whole grip, |F_x| = μ_px·R_z (Eq. 18)"
        if "slip" in at:
            text += f", slip {_pct(at['slip'])}"
        if "mu_px" in at:
            low = at["mu_px"] < LOW_MU * at["mu_px_median"]
            text += (f", on μ_px {at['mu_px']:.2f} against its median {at['mu_px_median']:.2f}"
                     + (" (a low-friction spot: a drop or a patch)" if low else ""))
        return text
    return "its WMI is 0 there"


def min_wmi_notes(s: dict, h) -> list[str]:
    """Where a minimum WMI prints as 0.000 (the window's, or the run's): which wheel, when,
    where, and why; a note for each."""
    run, win = s.get("min_wmi_run"), s.get("min_wmi")
    w0 = s.get("window_from", 0.0) or 0.0
    parts = []
    if run is not None and run <= WMI_ZERO:
        at = min_wmi_at(h)
        if at is not None and (at["t"] < w0 or not (win is not None and win <= WMI_ZERO)):
            parts.append(f"min WMI {at['wmi']:.3f} over the run is {at['wheel']} at t = {at['t']:.2f} s "
                         f"(x = {at['x']:.1f} m): {_why(at)}")
    if win is not None and win <= WMI_ZERO:
        at = min_wmi_at(h, w0)
        if at is not None:
            head = (f"min WMI {win:.3f} from t = {w0:g} s" if w0 > 0 else f"min WMI {win:.3f}")
            if at["wmi"] > WMI_ZERO:      # the summary's minimum (of every step) fell between logged rows
                head += (f" is a physics step between the logged rows; their lowest, {at['wmi']:.3f}, is")
            else:
                head += " is"
            text = f"{head} {at['wheel']} at t = {at['t']:.2f} s (x = {at['x']:.1f} m): {_why(at)}"
            if at.get("why") == "off the ground" and at.get("off_rows_time"):
                text += f"; some wheel was off the ground for {at['off_rows_time']:.2f} s of the window in all"
            parts.append(text)
    return [p + "." for p in parts]


def notes(s: dict, h) -> list[str]:
    """The notes of one run (possibly none), each a sentence."""
    return [n for n in (eta_note(s, h), braking_note(s, h)) if n] + min_wmi_notes(s, h)


def verdicts(s: dict) -> list[str]:
    """The console's lines on how a run ended: immobilized and why (summary.json's
    ``no_go_cause``), and a cone-index run's NRMM verdict (docs/cone-index.md)."""
    out = []
    if s.get("immobilized"):
        out.append(f"  immobilized: {s.get('no_go_cause') or 'the run stopped moving'} (summary.json no_go_cause)")
    if s.get("nrmm_go") is not None:
        out.append(f"  NRMM: {'go' if s['nrmm_go'] else 'no-go'} on the level (RCI {'≥' if s['nrmm_go'] else '<'} "
                   f"VCI_1 = {s['vci_1']:.1f} kPa; docs/cone-index.md)")
    return out
