"""The kernel's collision gate (MuJoCo contacts for the bodies only: docs/reference/model.md): the rims'
and the chassis box's collisions with the terrain are switched on only where a body can come
within the margin of the ground before the next gate, each body's clearance measured from
a plane tilted with the ground under it. Called by
:func:`hemob_mj.engine.kernel.stage_collision_gate`."""
from __future__ import annotations

import math

from hemob_mj.jitcache import njit
import numpy as np

from hemob_mj.mjcf.model import BELLY_TILES
from hemob_mj.engine.kstate import (IX_BOXGEOM, IX_RIMGEOM, IX_SAXIS, IX_SCPOS, IX_SCQUAT, IX_SCVEL, IX_SPOS, IX_SVEL, P_BOX, P_CONAFF, P_CONTYPE, P_GATE_MARGIN, P_RIM_HW, P_RIM_R, P_TDX, P_TDY, P_TNX, P_TNY, P_TX0, P_TY0)
from hemob_mj.physics.terrain import min_clearance_grid
from hemob_mj.physics.terrain import sample_point as terrain_sample


@njit(cache=True)
def _terrain_h(P, maps, x, y, smp):
    terrain_sample(maps, x, y, P[P_TX0], P[P_TDX], int(P[P_TNX]), P[P_TY0], P[P_TDY], int(P[P_TNY]), smp)
    return smp[0]


@njit(cache=True)
def clearance(P, maps, xlo, xhi, ylo, yhi, zc, xc, yc, gx, gy):
    """:func:`hemob_mj.physics.terrain.min_clearance_grid` on the kernel's terrain grid."""
    return min_clearance_grid(maps, P[P_TX0], P[P_TDX], int(P[P_TNX]), P[P_TY0], P[P_TDY], int(P[P_TNY]),
                              xlo, xhi, ylo, yhi, zc, xc, yc, gx, gy)


GATE_SLOPE_SPAN = 0.25    # m, the least half span of the secant that gives a body's ground slope


@njit(cache=True)
def ground_slope(P, maps, xc, yc, hx, hy, smp):
    """The terrain's secant slope (dh/dx, dh/dy) across a body's footprint (half extents
    hx, hy about its centre): the tilt of the plane its clearance is measured from. Any
    slope gives a safe bound (:func:`gate_collisions`); this one makes it tight on a
    smooth grade, where the body rides parallel to the ground."""
    hx = max(hx, GATE_SLOPE_SPAN)
    hy = max(hy, GATE_SLOPE_SPAN)
    gx = (_terrain_h(P, maps, xc + hx, yc, smp) - _terrain_h(P, maps, xc - hx, yc, smp)) / (2.0 * hx)
    gy = (_terrain_h(P, maps, xc, yc + hy, smp) - _terrain_h(P, maps, xc, yc - hy, smp)) / (2.0 * hy)
    return gx, gy


@njit(cache=True)
def _collide(P, g, contype, conaffinity, on):
    if on:
        contype[g], conaffinity[g] = int(P[P_CONTYPE]), int(P[P_CONAFF])
        return 1
    contype[g], conaffinity[g] = 0, 0
    return 0


@njit(cache=True)
def _gate_rims(P, IX, maps, sensordata, contype, conaffinity, horizon, smp):
    """The rims' part of :func:`gate_collisions`: a cylinder of radius r, half length hw
    about its unit axis a, translating at its centre's velocity."""
    margin = P[P_GATE_MARGIN]
    r = P[P_RIM_R]
    hw = P[P_RIM_HW]
    on = 0
    for i in range(4):
        a0 = sensordata[IX[IX_SAXIS + 3 * i]]
        a1 = sensordata[IX[IX_SAXIS + 3 * i + 1]]
        a2 = sensordata[IX[IX_SAXIS + 3 * i + 2]]
        p0 = sensordata[IX[IX_SPOS + 3 * i]]
        p1 = sensordata[IX[IX_SPOS + 3 * i + 1]]
        p2 = sensordata[IX[IX_SPOS + 3 * i + 2]]
        v0 = sensordata[IX[IX_SVEL + 3 * i]]
        v1 = sensordata[IX[IX_SVEL + 3 * i + 1]]
        v2 = sensordata[IX[IX_SVEL + 3 * i + 2]]
        # its horizontal half extents
        ex = r * math.sqrt(max(1.0 - a0 * a0, 0.0)) + hw * abs(a0)
        ey = r * math.sqrt(max(1.0 - a1 * a1, 0.0)) + hw * abs(a1)
        gx, gy = ground_slope(P, maps, p0, p1, ex, ey, smp)
        # the least of z − gx·(x − p0) − gy·(y − p1) over the cylinder: its support along
        # d = (−gx, −gy, 1), d·p0 − r·|d ⊥ a| − hw·|d·a| (d = ẑ: its lowest point)
        da = a2 - gx * a0 - gy * a1
        dd = 1.0 + gx * gx + gy * gy
        low = p2 - r * math.sqrt(max(dd - da * da, 0.0)) - hw * abs(da)
        wide = margin + math.sqrt(v0 * v0 + v1 * v1) * horizon
        c = clearance(P, maps, p0 - ex - wide, p0 + ex + wide, p1 - ey - wide, p1 + ey + wide, low, p0, p1, gx, gy)
        # within the margin (a distance: |d| times it measured along z) after moving d·v·horizon
        on += _collide(P, IX[IX_RIMGEOM + i], contype, conaffinity,
                       c < math.sqrt(dd) * margin + abs(v2 - gx * v0 - gy * v1) * horizon)
    return on


@njit(cache=True)
def _gate_box(P, IX, maps, sensordata, contype, conaffinity, horizon, smp):
    """The chassis box's part of :func:`gate_collisions`: its eight corners (the box whose
    tiles the model collides with: P_BOX, their union)."""
    c0, c1, c2 = (sensordata[IX[IX_SCPOS]], sensordata[IX[IX_SCPOS + 1]], sensordata[IX[IX_SCPOS + 2]])
    w, x, y, z = (sensordata[IX[IX_SCQUAT]], sensordata[IX[IX_SCQUAT + 1]],
                  sensordata[IX[IX_SCQUAT + 2]], sensordata[IX[IX_SCQUAT + 3]])
    r00, r01, r02 = 1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)
    r10, r11, r12 = 2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)
    r20, r21, r22 = 2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)
    corners = np.empty((8, 3))
    xlo, xhi, ylo, yhi = np.inf, -np.inf, np.inf, -np.inf
    k = 0
    for u in (-1.0, 1.0):
        for v in (-1.0, 1.0):
            for s in (-1.0, 1.0):
                bx = P[P_BOX + 3] + u * P[P_BOX]
                by = P[P_BOX + 4] + v * P[P_BOX + 1]
                bz = P[P_BOX + 5] + s * P[P_BOX + 2]
                wx = c0 + r00 * bx + r01 * by + r02 * bz
                wy = c1 + r10 * bx + r11 * by + r12 * bz
                corners[k, 0], corners[k, 1], corners[k, 2] = wx, wy, c2 + r20 * bx + r21 * by + r22 * bz
                xlo, xhi, ylo, yhi = min(xlo, wx), max(xhi, wx), min(ylo, wy), max(yhi, wy)
                k += 1
    xc, yc = 0.5 * (xlo + xhi), 0.5 * (ylo + yhi)
    gx, gy = ground_slope(P, maps, xc, yc, 0.5 * (xhi - xlo), 0.5 * (yhi - ylo), smp)
    # the least of z − gx·(x − xc) − gy·(y − yc) over the box: at a corner (d = ẑ: zlo)
    low = np.inf
    for k in range(8):
        low = min(low, corners[k, 2] - gx * (corners[k, 0] - xc) - gy * (corners[k, 1] - yc))
    # any point of the box moves at most |v| + |ω|·(its distance from the centre); the
    # spin rate is bounded by the corners' reach at 2 rad/s (beyond it the vehicle is
    # tumbling, and r22 below catches a tipped chassis)
    reach = math.sqrt(P[P_BOX] ** 2 + P[P_BOX + 1] ** 2 + P[P_BOX + 2] ** 2) + \
        math.sqrt(P[P_BOX + 3] ** 2 + P[P_BOX + 4] ** 2 + P[P_BOX + 5] ** 2)
    vel = math.sqrt(sensordata[IX[IX_SCVEL]] ** 2 + sensordata[IX[IX_SCVEL + 1]] ** 2 +
                    sensordata[IX[IX_SCVEL + 2]] ** 2) + 2.0 * reach
    wide = P[P_GATE_MARGIN] + vel * horizon
    c = clearance(P, maps, xlo - wide, xhi + wide, ylo - wide, yhi + wide, low, xc, yc, gx, gy)
    # a move by δ changes z − g·(x, y) by at most |d|·|δ|, d = (−gx, −gy, 1)
    on = c < math.sqrt(1.0 + gx * gx + gy * gy) * wide or r22 < 0.5
    for i in range(BELLY_TILES):          # its tiles (mjcf.model.belly), all of them or none
        _collide(P, IX[IX_BOXGEOM + i], contype, conaffinity, on)
    return 1 if on else 0


@njit(cache=True)
def gate_collisions(P, IX, maps, sensordata, contype, conaffinity, horizon):
    """Switch the rims' and the chassis box's collisions with the terrain on only where the
    body can come within ``P_GATE_MARGIN`` of the ground in the next ``horizon`` seconds, so
    that MuJoCo's height-field collision runs only when it can find a contact. Returns the
    number of bodies switched on.

    Each body's clearance is measured from a plane tilted with the ground under it (slope
    g, :func:`ground_slope`): the least of z − g·(x, y) over the body (exact: a corner of
    the box, the support of the rim's cylinder) puts the plane under the whole body, and
    its least height above the terrain's nodes under the body's extent, widened by the
    margin and by how far the body can travel meanwhile, bounds the gap exactly
    (:func:`clearance`). A terrain point within a distance δ of the body lies there, and
    its gap along z is below |d|·δ, d = (−g, 1); the body's motion changes the bound by at
    most |d| times its travel (the rims: d·v exactly). So a body is off only where no
    contact can exist, and the dynamics are those of the always-colliding model. On a
    smooth grade the plane follows the slope and the bodies stay off (with g = 0 it is
    the lowest point against the highest node)."""
    smp = np.empty(6)
    return (_gate_rims(P, IX, maps, sensordata, contype, conaffinity, horizon, smp)
            + _gate_box(P, IX, maps, sensordata, contype, conaffinity, horizon, smp))
