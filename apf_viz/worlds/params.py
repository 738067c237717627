"""Every parameter table by name, and the one way overrides are applied to them.

A scene file's ``[planner]``, ``[quadrotor]``, ``[controller]`` and ``[sim]`` tables,
``--set TABLE.KEY=VALUE`` on the command line and a slider in the app all change a
parameter the same way: :func:`override` (values that are already numbers) or
:func:`parse` (text), which find each field's kind from its type hint, check it, and
build the new table, whose own checks then run. Every failure is a
:class:`~apf_viz.checks.ParamError` with the key as data.

:class:`SimParams`, the simulation's steps and limits, lives here rather than in
:mod:`apf_viz.flight.simulation` so that the scene loader, which checks a scene's ``[sim]``
table, does not depend on the simulation.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, TypeVar

from apf_viz.checks import ParamError, brief, check_numbers, field_kinds, shown, too_large
from apf_viz.planning import PlannerParams
from apf_viz.vehicle.controller import ControllerParams
from apf_viz.vehicle.quadrotor import QuadrotorParams

MIN_DT_S = 1e-5
"""Shortest physics step, s (100 kHz; the default is 1 kHz)."""
MAX_TIME_S = 3600.0
"""Longest simulated time, control or record period and stall or escape time, s: an
hour's flight, at 1 kHz 3.6 million steps a vehicle."""
MAX_PHYSICS_STEPS = 3_600_000
"""Most physics steps a run may take, per vehicle (``t_max / dt``): an hour at the
default 1 kHz, some two minutes of wall-clock time here. A shorter step needs a shorter
flight: 100 kHz (:data:`MIN_DT_S`) for at most 36 s."""
MAX_RECORD_ROWS = 100_000
"""Most samples a run may record, per vehicle (``t_max / record_dt``): an hour at the
default 0.05 s is 72,000. A sample is 30 numbers, so a vehicle's recording stays under
about 25 MB as an array (some 60 MB while it is being recorded, 10 MB as CSV text per
10,000 rows)."""


@dataclass(frozen=True)
class SimParams:
    """Time steps, limits and the stall logic of a simulation."""

    dt: float = 0.001
    """Physics step, s (1 kHz)."""
    control_dt: float = 0.005
    """Period of sensing, planner and controller, s; a whole number of physics steps."""
    record_dt: float = 0.05
    """Period of the recorded trajectory, s; a whole number of control periods."""
    t_max: float = 240.0
    """Simulated time after which a run ends in ``timeout``, s."""
    stall_radius: float = 3.0
    """A vehicle that stays within this distance of a point, m, ..."""
    stall_time: float = 5.0
    """... for at least this long, s, ..."""
    stall_force: float = 1.0
    """... with the net force it flies, averaged over that time, below this, N, has
    stalled: its mean velocity is below ``2 stall_radius / stall_time`` and nothing
    pushes it on. The radius is wide enough to hold the limit cycle a vehicle can fall
    into where the modified repulsion jumps at ``d_o``."""
    escape_force: float = 2.0
    """Push along the falling direction to leave a saddle, N."""
    escape_distance: float = 2.0
    """The push lasts until the vehicle is this far from the saddle, m, ..."""
    escape_timeout: float = 10.0
    """... or for at most this long, s."""
    max_escapes: int = 3
    """Saddle escapes allowed near one place (within ``2 stall_radius +
    escape_distance`` of the last); a vehicle stalled there again after them has
    stopped in a ``local_minimum``."""
    cycle_radius: float = 8.0
    """A vehicle that stays within this distance of where it was, m (a loop of half this
    radius about its centre), ..."""
    cycle_time: float = 30.0
    """... for this long, s, ..."""
    cycle_progress: float = 1.0
    """... and comes no nearer the goal than this, m, is circling in a limit cycle: a
    trap, the outcome ``local_minimum`` with the event ``limit_cycle``. (The stall test
    above does not see it: the force it flies does not average small.)"""
    altitude_band: float = 2.0
    """Largest departure from the flight altitude before ``diverged``, m."""
    flip_tilt_deg: float = 80.0
    """Tilt beyond which the vehicle has flipped (``diverged``), deg, in ``(0, 180]``."""

    def __post_init__(self) -> None:
        check_numbers(self)
        if self.dt < MIN_DT_S:
            raise ParamError("dt", f"must be >= {MIN_DT_S} s, got {self.dt!r}")
        for name in ("control_dt", "record_dt", "t_max", "stall_time", "escape_timeout", "cycle_time"):
            if getattr(self, name) > MAX_TIME_S:
                raise ParamError(name, f"must be <= {MAX_TIME_S:.0f} s, got {getattr(self, name)!r}")
        if not 0 < self.flip_tilt_deg <= 180:
            raise ParamError("flip_tilt_deg", f"must be in (0, 180] deg, got {self.flip_tilt_deg!r}")
        if self.control_dt > self.t_max:
            raise ParamError(
                "control_dt",
                f"must be <= t_max ({self.t_max!r} s): a run ends at the first control period at or after t_max,"
                f" got {self.control_dt!r}",
            )
        steps = self.t_max / self.dt
        if steps > MAX_PHYSICS_STEPS * (1 + 1e-9):
            raise ParamError(
                "dt",
                f"{self.dt!r} s makes {steps:,.0f} physics steps of t_max = {self.t_max!r} s, more than the"
                f" {MAX_PHYSICS_STEPS:,} a run may take: make dt >= {self.t_max / MAX_PHYSICS_STEPS:.3g} s or t_max"
                " shorter",
            )
        rows = self.t_max / self.record_dt
        if rows > MAX_RECORD_ROWS * (1 + 1e-9):
            raise ParamError(
                "record_dt",
                f"{self.record_dt!r} s makes {rows:,.0f} recorded samples of t_max = {self.t_max!r} s, more than the"
                f" {MAX_RECORD_ROWS:,} a run may record: make record_dt >= {self.t_max / MAX_RECORD_ROWS:.3g} s or"
                " t_max shorter",
            )
        for name, unit in (("control_dt", self.dt), ("record_dt", self.control_dt)):
            ratio = getattr(self, name) / unit
            if ratio < 1 - 1e-9 or abs(ratio - round(ratio)) > 1e-6:
                raise ParamError(name, f"must be a whole multiple (>= 1) of {unit!r} s, got {getattr(self, name)!r}")

    @property
    def substeps(self) -> int:
        """Physics steps per control period."""
        return round(self.control_dt / self.dt)

    @property
    def record_every(self) -> int:
        """Control periods per recorded sample."""
        return round(self.record_dt / self.control_dt)

    @property
    def stall_samples(self) -> int:
        """Control periods a stall must last."""
        return round(self.stall_time / self.control_dt)

    @property
    def cycle_samples(self) -> int:
        """Control periods a limit cycle must last."""
        return round(self.cycle_time / self.control_dt)


TABLES: dict[str, type] = {
    "planner": PlannerParams,
    "quadrotor": QuadrotorParams,
    "controller": ControllerParams,
    "sim": SimParams,
}
"""The parameter tables by the name a scene file and ``--set`` give them."""

P = TypeVar("P")


def table_of(name: str) -> type:
    """The parameter table called ``name``; :class:`ParamError` (key ``name``) if none is."""
    try:
        return TABLES[name]
    except KeyError:
        raise ParamError(name, f"is not a parameter table (choose from {', '.join(TABLES)})") from None


def kind_of(cls: type, key: str) -> type:
    """``int`` or ``float``: the kind of field ``key`` of the table ``cls``."""
    kinds = field_kinds(cls)
    if key not in kinds:
        raise ParamError(key, f"unknown parameter (known: {brief(', '.join(kinds), 100)})")
    return kinds[key]


def coerce(cls: type, key: str, value: Any) -> float | int:
    """``value`` (a number, as a TOML file or a slider gives it) as the kind of field
    ``key`` of the table ``cls``: an ``int`` field takes an integer, a ``float`` field
    any real number (an integer becomes a float). Range checks are the table's own."""
    kind = kind_of(cls, key)
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        what = "an integer" if kind is int else "a number"
        raise ParamError(key, f"must be {what}, got {type(value).__name__} {shown(value)}")
    if kind is int:
        if not isinstance(value, int):
            if not (isinstance(value, float) and math.isfinite(value) and value == int(value)):
                raise ParamError(key, f"must be an integer, got {shown(value)}")
            value = int(value)  # a slider's 3.0
        if value.bit_length() > 1000:
            raise ParamError(key, too_large(value))
        return value
    if isinstance(value, int):
        try:
            return float(value)
        except OverflowError:
            raise ParamError(key, too_large(value)) from None
    return value


def parse(cls: type, key: str, text: str) -> float | int:
    """``text`` (``--set``, a number box) as the kind of field ``key`` of the table ``cls``."""
    kind = kind_of(cls, key)
    what = "an integer" if kind is int else "a number"
    stripped = text.strip()
    if len(stripped) > 400:
        raise ParamError(key, f"must be {what}, got a text of {len(stripped)} characters")
    try:
        value: float | int = int(stripped) if kind is int else float(stripped)
    except ValueError:
        raise ParamError(key, f"must be {what}, got {shown(text)}") from None
    if isinstance(value, float) and math.isnan(value):
        raise ParamError(key, f"must be {what}, got nan")
    return coerce(cls, key, value)


def override(base: P, values: Mapping[str, Any]) -> P:
    """``base`` (a parameter table) with ``values`` (field name -> number) applied: each
    value coerced to its field's kind, then the new table's own checks run. Raises
    :class:`ParamError` naming the first key that cannot be used; ``base`` is unchanged."""
    cls = type(base)
    typed = {key: coerce(cls, key, value) for key, value in values.items()}
    return dataclasses.replace(base, **typed)  # type: ignore[type-var]  # base is a dataclass instance
