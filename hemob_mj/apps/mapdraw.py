"""What the sweep's and the area's maps share: the go line along the cells' edges, the
units' borders, and the sweep axes' names in words and units. matplotlib is imported by
the functions that draw, not here."""
from __future__ import annotations

import numpy as np

GO = 0.9          # the go/no-go line: P(go) of 90 % reliability

# a sweep axis: (words, unit); "–" a dimensionless number, "" a choice or a switch
AXIS_WORDS = {
    "grade": ("grade, rise over run along x", "–"),
    "length": ("course length", "m"),
    "width": ("course width", "m"),
    "resolution": ("grid resolution", "m"),
    "roughness": ("roughness (0 off, 1 on)", ""),
    "variation": ("μ_px variation (0 off, 1 on)", ""),
    "start_x": ("start position x", "m"),
    "start_speed": ("start speed", "m/s"),
    "speed": ("commanded speed", "m/s"),
    "power": ("commanded power", "W"),
    "duration": ("run duration", "s"),
    "goal": ("goal distance", "m"),
}
SEGMENT_WORDS = {
    "mu_px": ("peak friction μ_px", "–"),
    "k": ("slip stiffness k", "–"),
    "f_r": ("rolling resistance f_r", "–"),
    "grade": ("grade", "–"),
    "x0": ("start x0", "m"),
    "x1": ("end x1", "m"),
    "track": ("track", ""),
}
TRACK_WORDS = {"both": "both tracks", "left": "left track", "right": "right track"}


def axis_label(name: str, doc: dict | None = None, wrap: int | None = None) -> str:
    """A sweep axis in words and its unit: ``grade`` → "grade, rise over run along x (–)",
    ``segment.0.mu_px`` → "peak friction μ_px of segment 0 (both tracks, x 10–30 m) (–)",
    where the sweep's spec ``doc`` gives the segment; an unknown name as it is. ``wrap``:
    lines of at most that many characters."""
    text = _axis_label(name, doc)
    if wrap:
        import textwrap
        return "\n".join(textwrap.wrap(text, wrap, break_long_words=False))
    return text


def _axis_label(name: str, doc: dict | None) -> str:
    if name.startswith("segment."):
        _, i, fld = name.split(".", 2)
        words, unit = SEGMENT_WORDS.get(fld, (fld, ""))
        where = ""
        try:
            seg = (doc or {})["scenario"]["segment"][int(i)]
            parts = [TRACK_WORDS.get(seg.get("track", "both"), str(seg.get("track")))]
            if seg.get("x0") is not None and seg.get("x1") is not None and fld not in ("x0", "x1"):
                parts.append(f"x {float(seg['x0']):g}–{float(seg['x1']):g} m")
            where = f" ({', '.join(parts)})"
        except (KeyError, IndexError, TypeError, ValueError):
            pass
        text = f"{words} of segment {i}{where}"
    else:
        text, unit = AXIS_WORDS.get(name, (name, ""))
    return f"{text} ({unit})" if unit else text


def go_boundary(x_edges, y_edges, Z, level: float = GO) -> list:
    """The go line of a map of cells (``Z[j, i]`` the value of the cell between
    ``x_edges[i:i+2]`` and ``y_edges[j:j+2]``): the cell edges between a cell at ≥ ``level``
    and a neighbour below it, as segments ((x0, y0), (x1, y1)). A cell without a value
    (NaN) and the map's outer edge bound nothing: the line separates what was measured to
    go from what was measured not to."""
    Z = np.asarray(Z, float)
    xe, ye = np.asarray(x_edges, float), np.asarray(y_edges, float)
    known = np.isfinite(Z)
    go = known & (np.nan_to_num(Z, nan=-np.inf) >= level)
    segs = []
    ny, nx = Z.shape
    for j in range(ny):
        for i in range(nx - 1):        # the vertical edge x = xe[i + 1] between columns i, i + 1
            if known[j, i] and known[j, i + 1] and go[j, i] != go[j, i + 1]:
                segs.append(((xe[i + 1], ye[j]), (xe[i + 1], ye[j + 1])))
    for j in range(ny - 1):            # the horizontal edge y = ye[j + 1] between rows j, j + 1
        for i in range(nx):
            if known[j, i] and known[j + 1, i] and go[j, i] != go[j + 1, i]:
                segs.append(((xe[i], ye[j + 1]), (xe[i + 1], ye[j + 1])))
    return segs


def draw_go_boundary(ax, x_edges, y_edges, Z, level: float = GO, lw: float = 1.6, color="k"):
    """:func:`go_boundary` drawn on ``ax`` (a LineCollection, gid ``go-line``); None where
    there is no such edge."""
    from matplotlib.collections import LineCollection
    segs = go_boundary(x_edges, y_edges, Z, level)
    if not segs:
        return None
    lc = LineCollection(segs, colors=color, linewidths=lw, capstyle="projecting", zorder=4)
    lc.set_gid("go-line")
    ax.add_collection(lc)
    return lc


def draw_cell_borders(ax, x_edges, y_edges, valid=None, color="0.25", lw: float = 0.4):
    """Every cell's border on ``ax`` (a LineCollection, gid ``unit-borders``): the edges of
    the cells ``valid`` (all where None)."""
    from matplotlib.collections import LineCollection
    xe, ye = np.asarray(x_edges, float), np.asarray(y_edges, float)
    ny, nx = len(ye) - 1, len(xe) - 1
    v = np.ones((ny, nx), bool) if valid is None else np.asarray(valid, bool)
    segs = set()
    for j, i in zip(*np.nonzero(v)):
        x0, x1, y0, y1 = xe[i], xe[i + 1], ye[j], ye[j + 1]
        segs |= {((x0, y0), (x1, y0)), ((x0, y1), (x1, y1)), ((x0, y0), (x0, y1)), ((x1, y0), (x1, y1))}
    if not segs:
        return None
    lc = LineCollection(sorted(segs), colors=color, linewidths=lw, zorder=3)
    lc.set_gid("unit-borders")
    ax.add_collection(lc)
    return lc
