"""A Simulation's log rows: a block of rows as columns (:meth:`RowsMixin.rows_columns`), and
the History the run loop fills with them (tests/reference_stepper.py builds them row by row)."""
from __future__ import annotations

import math

import numpy as np

from hemob_mj.engine.task import DRIVE_OMEGA0


def quat_to_euler(q):
    """(roll, pitch, yaw) of a unit quaternion w, x, y, z (ZYX convention)."""
    w, x, y, z = q
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw


def front_steer(sd, fl, fr, cq):
    """rad, the mean front-wheel steer angle (left +) of each row of sensordata ``sd`` (n, nsd):
    atan(−a_x/a_y) of each front wheel's spin axis (world; columns ``fl``, ``fr``) in the
    chassis frame (quaternion columns ``cq``: w, x, y, z), averaged over the two."""
    w, x, y, z = (sd[:, c] for c in cq)
    ex0, ex1, ex2 = 1 - 2 * (y * y + z * z), 2 * (x * y + w * z), 2 * (x * z - w * y)   # chassis x axis
    ey0, ey1, ey2 = 2 * (x * y - w * z), 1 - 2 * (x * x + z * z), 2 * (y * z + w * x)   # chassis y axis
    total = 0.0
    for ax_i in (fl, fr):
        a0, a1, a2 = (sd[:, c] for c in ax_i)
        ax = a0 * ex0 + a1 * ex1 + a2 * ex2
        ay = a0 * ey0 + a1 * ey1 + a2 * ey2
        total = total + np.arctan2(np.where(ay >= 0, -ax, ax), np.abs(ay))
    return 0.5 * total


class DiagBlock:
    """The built-in adaptive controller's diagnostics of a block of rows, as arrays; each row's
    dict (AdaptiveHEPTU.diagnostics of the instant before it, with the true μ_px and k under
    the wheels) is made only when read, so a block costs no Python per row."""

    KEYS = ("mu_hat", "k_hat", "u_choice", "mu_true", "k_true")

    def __init__(self, mu_hat, k_hat, u_choice, mu_true, k_true):
        self.arrays = (mu_hat, k_hat, u_choice, mu_true, k_true)

    def __len__(self) -> int:
        return len(self.arrays[2])

    def tolist(self) -> list[dict]:
        keys = self.KEYS
        return [dict(zip(keys, vals)) for vals in zip(*(a.tolist() for a in self.arrays))]

    def __iter__(self):
        return iter(self.tolist())

    def __getitem__(self, j):
        return self.tolist()[j]


def has_diag(diag) -> bool:
    """Whether a block's ``diag`` column (a list, or a DiagBlock) holds any diagnostics."""
    return isinstance(diag, DiagBlock) or any(d is not None for d in diag)


class History:
    """Logged rows as columns. ``rows``: each key's list of values; ``h[key]``: a float array.
    Rows come one at a time (:meth:`add`) or as blocks of columns (:meth:`extend`), kept as
    given and turned into lists only when ``rows`` is read."""

    def __init__(self):
        self._cols: dict[str, list] = {}      # key → chunks: lists of values, or arrays

    def add(self, row: dict):
        for k, v in row.items():
            ch = self._cols.get(k)
            if ch is None:
                self._cols[k] = [[v]]
            elif type(ch[-1]) is list:
                ch[-1].append(v)
            else:
                ch.append([v])

    def extend(self, cols: dict):
        """Rows given as columns (arrays or lists of equal length)."""
        for k, v in cols.items():
            self._cols.setdefault(k, []).append(v)

    @property
    def rows(self) -> dict:
        for k, ch in self._cols.items():
            if len(ch) != 1 or type(ch[0]) is not list:
                out = []
                for c in ch:
                    out.extend(c.tolist() if isinstance(c, (np.ndarray, DiagBlock)) else c)
                self._cols[k] = [out]
        return {k: ch[0] for k, ch in self._cols.items()}

    def __len__(self) -> int:
        ch = self._cols.get("t", [])
        return sum(len(c) for c in ch)

    def __getitem__(self, k) -> np.ndarray:
        ch = self._cols[k]
        if all(isinstance(c, np.ndarray) for c in ch):
            return np.concatenate(ch).astype(float, copy=False) if len(ch) != 1 else ch[0].astype(float)
        return np.asarray(self.rows[k], dtype=float)

    def __contains__(self, k):
        return k in self._cols


class RowsMixin:
    """A Simulation's log rows (the buffer's layout is ``row_cols``, set by ``begin_rows``)."""

    @property
    def estimates_in_state(self) -> bool:
        """Whether each row's S holds the adaptive controller's estimates and choice (the
        plugin runs it) rather than Python diagnostics of each instant."""
        return self._kP[self._K.P_KCTRL] == self._K.KCTRL_ADAPTIVE and self.instants_compiled

    def rows_columns(self, buf: np.ndarray, count: int, marks=None) -> dict:
        """The first ``count`` rows of a :meth:`run_rows` buffer as columns: per key an array
        (a list for None and the diagnostics), value for value what the tests' reference
        ``row_of`` gives. ``marks``: (first row, diagnostics) of a Python controller's
        instants (default: the last run_rows call's). The arrays are copies: ``buf`` may be
        refilled."""
        K, c = self._K, self.row_cols
        b = buf[:count]
        O, S = b[:, c["O"]:c["S"]], b[:, c["S"]:c["S"] + K.S_SIZE]
        sd = b[:, c["sd"]:c["xpos"]]
        col = lambda a, i: a[:, i].copy()
        blk = lambda a, i, w=4: a[:, i:i + w].copy()
        w0cmd = col(b, K.R_W0CMD)
        heptu = self.topology == "heptu"
        n = count
        cols = {
            "t": col(b, K.R_T), "x": col(sd, self.s_cpos[0]), "y": col(sd, self.s_cpos[1]),
            "z": col(sd, self.s_cpos[2]), "roll": col(b, K.R_ROLL), "pitch": col(b, K.R_PITCH),
            "yaw": col(b, K.R_YAW), "v_x": col(b, K.R_VX),
            "omega0": col(O, K.O_W0), "t_in": col(O, K.O_TIN), "p_in": col(O, K.O_PIN),
            "v_a": col(O, K.O_VA), "v_a_star": col(O, K.O_VAS), "s_delta_a": col(O, K.O_SDA),
            "eta_vmp": col(O, K.O_ETA), "vmi": col(O, K.O_VMI)}
        for key, at in (("w_omega", K.O_OMEGA), ("w_v_x", K.O_VX)):
            cols[key] = blk(O, at)
        cols["w_slip"] = blk(S, K.S_SLIP)
        for key, at in (("w_f_x", K.O_FX), ("w_f_y", K.O_FY), ("w_r_z", K.O_RZ), ("w_mu_px", K.O_MU),
                        ("w_k", K.O_K), ("w_f_r", K.O_FR), ("w_torque", K.O_TORQUE), ("w_wmi", K.O_WMI),
                        ("w_sinkage", K.O_SINKAGE), ("w_f_rc", K.O_FRC)):
            cols[key] = blk(O, at)
        cols["u_hept"] = col(S, K.S_UMEAS) if heptu else [None] * n
        cols["u_hept_cmd"] = col(b, K.R_UCMD) if self.u_cmd is not None else [None] * n
        for key, at in (("t_brake", K.O_TBRK), ("omega_ring", K.O_WRING), ("p_brake", K.O_PBRK)):
            cols[key] = col(O, at) if heptu else np.zeros(n)
        cols["m_h"] = blk(O, K.O_MH1, 2)
        cols["omega0_cmd"], cols["steer_cmd"], cols["p_shafts"] = w0cmd, col(b, K.R_STEER), col(O, K.O_PSHAFT)
        fl, fr, cq = self.s_axis[0], self.s_axis[1], self.s_cquat
        cols["steer"] = front_steer(np.ascontiguousarray(sd), fl, fr, cq)
        if self.route.default:      # the line y = 0 along +x: the arc length is x, the offset y
            cols["s_route"], cols["e_y"] = cols["x"].copy(), cols["y"].copy()
        else:
            cols["s_route"], cols["e_y"] = col(S, K.S_SROUTE), col(S, K.S_EY)
        for key, at in (("diff_torque_delta", K.O_DIFF_DT), ("diff_speed_delta", K.O_DIFF_DW),
                        ("diff_power_loss", K.O_DIFF_P)):
            cols[key] = blk(O, at, 3)
        diag = [None] * n
        marks = self._row_diag if marks is None else marks
        if self.estimates_in_state:
            # the plugin's adaptive controller: its estimates and choice as each row holds them
            th = S[:, K.S_THETA:K.S_THETA + 8]
            diag = DiagBlock(th[:, 0::2].copy(), th[:, 1::2].copy(), col(S, K.S_ULAST), cols["w_mu_px"],
                             cols["w_k"])
        elif marks:
            # each row: the diagnostics of the instant before it, with the true μ_px and k
            mu, k = cols["w_mu_px"].tolist(), cols["w_k"].tolist()
            bounds = [a for a, _ in marks[1:]] + [n]
            for (a, dg), b_ in zip(marks, bounds):
                for j in range(a, min(b_, n)):
                    diag[j] = dg | {"mu_true": mu[j], "k_true": k[j]}
        cols["diag"] = diag
        p = self.protocol
        cols["driving"] = (w0cmd > DRIVE_OMEGA0) | (p.kind == "power" and p.power > 0)
        return cols

    def driving(self, omega0_cmd: float | None = None) -> bool:
        """Whether the power unit is commanded to drive (the immobility rule's condition)."""
        w = self.omega0_cmd if omega0_cmd is None else omega0_cmd
        return w > DRIVE_OMEGA0 or (self.protocol.kind == "power" and self.protocol.power > 0)
