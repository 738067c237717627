"""The columns of a recorded trajectory, by name: the one place that knows their order.

A trajectory is an array ``(T, len(COLUMNS))``, one row per recorded sample. Every
read and write names its column: ``rows[:, Col.F_x]`` for one, ``rows[:, F]`` (the
groups below) for a vector, or by the name the CSV header and the JSON use
(``RunResult["F_x"]``, :func:`index`). The CSV header is ``name [unit]`` for each.
"""

from __future__ import annotations

import enum
import math

import numba


class Col(enum.IntEnum):
    """A column of a recorded trajectory; its name is the CSV header's (without the unit)."""

    t = 0
    x = 1
    y = 2
    z = 3
    vx = 4
    vy = 5
    vz = 6
    roll = 7
    pitch = 8
    yaw = 9
    p = 10
    q = 11
    r = 12
    w1 = 13
    w2 = 14
    w3 = 15
    w4 = 16
    F_att_x = 17
    F_att_y = 18
    F_rep_x = 19
    F_rep_y = 20
    F_virtual_x = 21
    F_virtual_y = 22
    F_damp_x = 23
    F_damp_y = 24
    F_x = 25
    F_y = 26
    potential = 27
    clearance = 28


UNITS: dict[Col, str] = {
    Col.t: "s",
    Col.x: "m", Col.y: "m", Col.z: "m",
    Col.vx: "m/s", Col.vy: "m/s", Col.vz: "m/s",
    Col.roll: "deg", Col.pitch: "deg", Col.yaw: "deg",
    Col.p: "rad/s", Col.q: "rad/s", Col.r: "rad/s",
    Col.w1: "rad/s", Col.w2: "rad/s", Col.w3: "rad/s", Col.w4: "rad/s",
    Col.F_att_x: "N", Col.F_att_y: "N",
    Col.F_rep_x: "N", Col.F_rep_y: "N",
    Col.F_virtual_x: "N", Col.F_virtual_y: "N",
    Col.F_damp_x: "N", Col.F_damp_y: "N",
    Col.F_x: "N", Col.F_y: "N",
    Col.potential: "J",
    Col.clearance: "m",
}  # fmt: skip

COLUMNS: tuple[tuple[str, str], ...] = tuple((c.name, UNITS[c]) for c in Col)
"""Columns of a recorded trajectory: name and unit. ``F_rep`` sums the real obstacles'
repulsion, ``F_virtual`` the virtual obstacles'; ``F`` is the resultant the controller
flies (with an escape push, if one is under way); ``clearance`` is the distance from the
vehicle's body to the nearest obstacle's surface."""


def _span(first: Col, last: Col) -> slice:
    return slice(int(first), int(last) + 1)


POSITION = _span(Col.x, Col.z)
"""x, y, z, m."""
XY = _span(Col.x, Col.y)
"""x, y, m: the horizontal position."""
VELOCITY = _span(Col.vx, Col.vz)
"""vx, vy, vz, m/s."""
EULER = _span(Col.roll, Col.yaw)
"""roll, pitch, yaw, deg."""
RATES = _span(Col.p, Col.r)
"""Body rates p, q, r, rad/s."""
ROTORS = _span(Col.w1, Col.w4)
"""Rotor speeds w1-w4, rad/s."""
F_ATT = _span(Col.F_att_x, Col.F_att_y)
F_REP = _span(Col.F_rep_x, Col.F_rep_y)
F_VIRTUAL = _span(Col.F_virtual_x, Col.F_virtual_y)
F_DAMP = _span(Col.F_damp_x, Col.F_damp_y)
F = _span(Col.F_x, Col.F_y)
"""Forces, N, ``(x, y)`` each."""

GROUPS: dict[str, slice] = {
    "position": POSITION,
    "xy": XY,
    "velocity": VELOCITY,
    "euler": EULER,
    "rates": RATES,
    "rotors": ROTORS,
    "F_att": F_ATT,
    "F_rep": F_REP,
    "F_virtual": F_VIRTUAL,
    "F_damp": F_DAMP,
    "F": F,
}
"""The vector columns by name: ``trajectory[:, GROUPS["F"]]`` is ``(T, 2)``."""


def index(name: str) -> int | slice:
    """The column (an int) or the group of columns (a slice) called ``name``."""
    if name in Col.__members__:
        return int(Col[name])
    if name in GROUPS:
        return GROUPS[name]
    known = ", ".join([*Col.__members__, *GROUPS])
    raise KeyError(f"no trajectory column {name!r} (known: {known})")


@numba.njit(cache=True, nogil=True)
def fill_row(rows, k, t, state, rotors, sums, force, potential, clearance):
    """Row ``rows[k]`` of vehicle ``k``'s sample at ``t``, s, from its state (the columns
    of :class:`apf_viz.vehicle.quadrotor.S`: position, velocity, Euler angles in rad, body
    rates), rotor speeds, the field's sums ``sums`` ``(5, N, 2)`` (attraction, repulsion,
    virtual repulsion, damping, total), the force flown, the potential and the clearance:
    the row the simulation records, for compiled loops (the same numbers as numpy's)."""
    row = rows[k]
    row[0] = t
    for c in range(6):  # position and velocity: state columns 0-5
        row[1 + c] = state[k, c]
    for c in range(6, 9):  # Euler angles, rad -> deg
        row[1 + c] = math.degrees(state[k, c])
    for c in range(9, 12):  # body rates
        row[1 + c] = state[k, c]
    for c in range(4):
        row[13 + c] = rotors[k, c]
    for part in range(4):  # attraction, repulsion, virtual, damping
        row[17 + 2 * part] = sums[part, k, 0]
        row[18 + 2 * part] = sums[part, k, 1]
    row[25], row[26] = force[k, 0], force[k, 1]
    row[27] = potential[k]
    row[28] = clearance[k]
