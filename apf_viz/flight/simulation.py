"""Planner -> controller -> dynamics, for N vehicles at once; outcomes and recording.

Every control period (``control_dt``) each running vehicle senses the obstacles within
its range, evaluates its planner's field, and the controller sets its rotor speeds;
the rigid body then advances ``control_dt / dt`` physics steps with those speeds held.
The state of all vehicles is held as arrays over vehicles: one vehicle is the case
N = 1 of the same code. Vehicles that end drop out of the working arrays.

A run ends with one :class:`Outcome`. Stalls are told apart by the shape of the field
where the vehicle stopped (see :meth:`Simulation._classify_stall`): a true local
minimum ends the run; a saddle (an unstable equilibrium, such as the one an exactly
symmetric scene puts in front of a virtual obstacle) is left by a small push along the
direction in which the potential falls, as any disturbance would. Both are
deterministic: the same scene and parameters give the same trajectory.
"""

from __future__ import annotations

import dataclasses
import enum
import math
import threading
import time
import types
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numba
import numpy as np
from numba import prange

from apf_viz.flight import trajectory
from apf_viz.flight.trajectory import COLUMNS, Col, fill_row
from apf_viz.planning import (
    ESCAPE_EVENT,
    PLANNERS,
    Compiled,
    Crew,
    FieldModel,
    FieldSums,
    Guidance,
    Member,
    PlannerParams,
    Reaction,
    State,
    build_or_refuse,
    choose_planner,
    field_sums,
    get_planner,
    governor,
    potentials,
    stack_models,
)
from apf_viz.planning.governor import govern_loop
from apf_viz.planning.guides import map_pull
from apf_viz.planning.model import field_sums_loop
from apf_viz.planning.solver import MapSolver
from apf_viz.vehicle import quadrotor
from apf_viz.vehicle.controller import COLUMNS as CONTROL_COLUMNS
from apf_viz.vehicle.controller import ControllerParams, Gains, control, control_loop, minimum
from apf_viz.vehicle.quadrotor import COLUMNS as PHYSICS_COLUMNS
from apf_viz.vehicle.quadrotor import Fleet, QuadrotorParams, S, integrate
from apf_viz.worlds import scene as scenes
from apf_viz.worlds.params import SimParams, override
from apf_viz.worlds.scene import Scene


class Outcome(enum.Enum):
    """How a run ended."""

    RUNNING = "running"
    GOAL = "goal"
    """Within the goal tolerance."""
    LOCAL_MINIMUM = "local_minimum"
    """Trapped away from the goal: stopped in a true local minimum of the potential
    (event ``local_minimum``), or circling in a limit cycle (event ``limit_cycle``)."""
    COLLISION = "collision"
    """The vehicle's body touched an obstacle."""
    OUT_OF_BOUNDS = "out_of_bounds"
    """The vehicle's centre left the closed box of the world's bounds."""
    DIVERGED = "diverged"
    """A non-finite state, a flip, or a departure from the altitude band."""
    TIMEOUT = "timeout"
    """Still flying at ``t_max``."""
    NO_PATH = "no_path"
    """No path to the goal on the map the vehicle has sensed, the unknown taken as free:
    none exists (``escape`` once trapped; ``harmonic`` at once)."""
    REFUSED = "refused"
    """Not flown: the planner cannot be built for this scene (its virtual discs or
    agents, or its navigation grid, beyond the limits); :attr:`RunResult.reason` says why."""


_CODES = list(Outcome)
_CODE = {o: i for i, o in enumerate(_CODES)}


@dataclass(frozen=True)
class Vehicle:
    """One vehicle to fly: a scene, a planner and every parameter."""

    scene: Scene
    planner: str
    params: PlannerParams
    quadrotor: QuadrotorParams = QuadrotorParams()
    controller: ControllerParams = ControllerParams()


def make_vehicle(
    scene: Scene, planner: str | None = None, overrides: Mapping[str, Mapping[str, Any]] | None = None
) -> Vehicle:
    """The vehicle that flies ``scene`` with ``planner`` (default: the scene's, else
    :data:`~apf_viz.planning.DEFAULT_PLANNER`): that planner's defaults, then the scene's
    overrides, then ``overrides`` (by table: ``planner``, ``quadrotor``, ``controller``),
    each applied by :func:`apf_viz.worlds.params.override`. Planner parameters apply only where
    the planner uses them (:attr:`Planner.uses`), so one scene's ``[planner]`` table
    serves every planner in a comparison. Raises :class:`~apf_viz.checks.ParamError`."""
    overrides = overrides or {}
    spec = choose_planner(planner, scene.planner)
    mine = {
        k: v
        for source in (scene.overrides.get("planner", {}), overrides.get("planner", {}))
        for k, v in source.items()
        if k in spec.uses
    }
    params = override(spec.defaults, mine)
    quad = override(scene.params("quadrotor"), overrides.get("quadrotor", {}))
    ctrl = override(scene.params("controller"), overrides.get("controller", {}))
    return Vehicle(scene, spec.name, params, quad, ctrl)


def sim_params(scene: Scene, overrides: Mapping[str, Any] | None = None) -> SimParams:
    """The scene's ``[sim]`` table over the defaults, then ``overrides``."""
    return override(scene.params("sim"), overrides or {})


@dataclass(frozen=True)
class Event:
    """Something that happened to a vehicle during a run."""

    t: float
    """Simulated time, s."""
    kind: str
    """``"saddle_escape"`` or ``"local_minimum"``."""
    position: tuple[float, float]
    """Where, m."""
    direction: tuple[float, float] | None = None
    """For an escape: the unit direction of the push."""


@dataclass(frozen=True)
class RunResult:
    """One vehicle's run: outcome, figures and trajectory."""

    vehicle: Vehicle
    outcome: Outcome
    time_s: float
    """Simulated time at the end, s."""
    steps: int
    """Physics steps taken."""
    path_length_m: float
    """Horizontal distance flown, m."""
    min_clearance_m: float
    """Smallest distance between the vehicle's body and an obstacle's surface, m."""
    max_tilt_deg: float
    """Largest tilt from level, deg."""
    final_position: tuple[float, float, float]
    """x, y, z at the end, m."""
    trajectory: np.ndarray
    """Recorded samples, ``(T, len(COLUMNS))``; read a column by name with
    ``result["F_x"]`` or :meth:`columns`."""
    events: tuple[Event, ...] = ()
    reason: str = ""
    """Why the planner was refused (the outcome ``refused``), in one line naming the
    parameter (``"planner.robot_width: 16 m closes more than ..."``); ``""`` otherwise."""

    def __getitem__(self, name: str) -> np.ndarray:
        """The trajectory's column ``name`` (a :data:`~apf_viz.flight.trajectory.COLUMNS` name:
        ``(T,)``) or group of columns (a :data:`~apf_viz.flight.trajectory.GROUPS` name, such as
        ``"xy"`` or ``"F_att"``: ``(T, k)``), as a read-only view."""
        column = self.trajectory[:, trajectory.index(name)]
        column.flags.writeable = False
        return column

    def columns(self) -> dict[str, np.ndarray]:
        """Every column of the trajectory by name, ``(T,)`` each, in the CSV's order."""
        return {c.name: self[c.name] for c in Col}

    def summary(self) -> dict[str, Any]:
        """The figures as a JSON-ready dict; a non-finite figure (no obstacles, so no
        clearance; a state that diverged to nan) is ``None``."""

        def num(x: float, digits: int) -> float | None:
            return round(x, digits) if math.isfinite(x) else None

        return {
            "scene": self.vehicle.scene.name,
            "planner": self.vehicle.planner,
            "outcome": self.outcome.value,
            "time_s": num(self.time_s, 6),
            "path_length_m": num(self.path_length_m, 4),
            "min_clearance_m": num(self.min_clearance_m, 4),
            "max_tilt_deg": num(self.max_tilt_deg, 4),
            "final_position": [num(v, 4) for v in self.final_position],
            "steps": self.steps,
            "escapes": sum(e.kind == "saddle_escape" for e in self.events),
            "reason": self.reason or None,
        }


@dataclass
class _Working:
    """Arrays of the vehicles still running (rows match ``ids``)."""

    ids: np.ndarray
    state: np.ndarray
    known: np.ndarray
    active: np.ndarray
    """``model.active(known)``: recomputed only when a vehicle senses something new."""
    model: FieldModel
    fleet: Fleet
    gains: Gains
    altitude: np.ndarray
    tolerance: np.ndarray
    bounds: np.ndarray
    """The world's box, ``(N, 4)``: xmin, xmax, ymin, ymax in m."""
    anchor: np.ndarray
    """Where the current stall window started, m."""
    xy_sum: np.ndarray
    force_sum: np.ndarray
    count: np.ndarray
    """Samples in the window since ``anchor``: its positions and forces summed."""
    cycle_anchor: np.ndarray
    """Where the current limit-cycle window started, m."""
    cycle_xy_sum: np.ndarray
    cycle_count: np.ndarray
    """Samples in that window, and their positions summed."""
    cycle_goal_distance: np.ndarray
    """The distance to the goal where that window started, m."""
    escape_dir: np.ndarray
    escape_from: np.ndarray
    escape_start: np.ndarray
    escapes: np.ndarray
    path_length: np.ndarray
    min_clearance: np.ndarray
    min_tilt_cos: np.ndarray
    """Cosine of the largest tilt so far (cheaper to track than the angle)."""
    governed: np.ndarray
    """Which rows fly through the speed governor (:attr:`~apf_viz.planning.Planner.governed`)."""
    stop_margin: np.ndarray
    brake: np.ndarray
    speed_cap: np.ndarray
    a_cap: np.ndarray
    """The governor's clearance beyond the airframe, m; its deceleration, m/s^2; the top
    speed, m/s; the largest acceleration it asks for, m/s^2 (:func:`apf_viz.planning.governor.govern`)."""

    def take(self, keep: np.ndarray) -> _Working:
        """The rows where ``keep`` is true."""
        index = np.flatnonzero(keep)
        out = {}
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            out[f.name] = value[index] if isinstance(value, np.ndarray) else value.take(index)
        return _Working(**out)


class Simulation:
    """N vehicles flown together at fixed steps. Deterministic; no wall clock."""

    def __init__(
        self,
        vehicles: Sequence[Vehicle],
        params: SimParams = SimParams(),
        *,
        state: np.ndarray | None = None,
        known: np.ndarray | None = None,
        solver: MapSolver | None = None,
        modes: Sequence[State | None] | None = None,
    ):
        """``state`` ``(N, 12)`` (columns :class:`~apf_viz.vehicle.quadrotor.S`) starts the
        vehicles elsewhere than hovering at their scenes' starts, and ``known``
        ``(N, M)`` marks obstacles as already sensed
        (column ``j`` is obstacle ``j`` of the vehicle's scene): together they resume a
        flight in a world that was edited mid-flight. Time restarts at 0 s. A
        ``solver`` shared by the simulations of one flight solves the navigation maps
        of a world edited mid-flight off this thread (:class:`~apf_viz.planning.guides.MapSolver`);
        without one, every map is solved at the step that needs it. ``modes`` resume
        the guided vehicles' :class:`~apf_viz.planning.planner.State` (escaping or not, where they
        were trapped), by vehicle, its times on this simulation's clock."""
        if not vehicles:
            raise ValueError("a simulation needs at least one vehicle")
        self.vehicles = list(vehicles)
        self.params = params
        n = len(self.vehicles)
        built = [build_or_refuse(get_planner(v.planner), v.params, v.scene.obstacle_array(), v.scene.goal)
                 for v in self.vehicles]  # fmt: skip
        self.reasons: list[str] = [why for _, why in built]
        """Why each vehicle's planner was refused (``""``: it flies); a refused vehicle
        ends at once with the outcome ``refused``."""
        model = stack_models([m for m, _ in built])
        self.model = model
        """The vehicles' fields stacked (obstacles padded to a common count)."""
        fleet = Fleet.of([v.quadrotor for v in self.vehicles])
        if state is None:
            start = np.array([[*v.scene.start, v.scene.altitude] for v in self.vehicles])
            state = quadrotor.hover_state(start)
        else:
            state = np.array(state, dtype=float)
            if state.shape != (n, S.SIZE):
                raise ValueError(f"state must have shape ({n}, {S.SIZE}), got {state.shape}")
            start = state[:, S.POS]
        m = model.obstacle_valid.shape[1]
        sensed = np.zeros((n, m), dtype=bool)
        if known is not None:
            known = np.asarray(known, dtype=bool)
            if known.ndim != 2 or known.shape[0] != n or known.shape[1] > m:
                raise ValueError(f"known must have shape ({n}, <= {m}), got {known.shape}")
            sensed[:, : known.shape[1]] = known
            sensed &= model.obstacle_valid
        self._tick = 0
        self._flip_cos = math.cos(math.radians(params.flip_tilt_deg))
        self.crews: list[tuple[Crew, np.ndarray]] = []
        """Each planner's :class:`~apf_viz.planning.planner.Crew` (the per-vehicle state of
        the planners that keep one: ``harmonic``'s and ``escape``'s maps) with the
        vehicles it holds."""
        self._crew_of: dict[int, Crew] = {}
        by_planner: dict[str, list[Member]] = {}
        for i, v in enumerate(self.vehicles):
            if not self.reasons[i]:
                mode = modes[i] if modes is not None else None
                member = Member(i, v.scene.bounds, v.scene.obstacle_array(), v.scene.goal, v.params,
                                v.quadrotor.body_radius, mode)  # fmt: skip
                by_planner.setdefault(v.planner, []).append(member)
        for name, members in by_planner.items():
            crew, refused = get_planner(name).crew(members, solver)
            for vid, why in refused.items():  # its grid beyond the limit: refused, as a field beyond its discs is
                self.reasons[vid] = why
            if crew is not None:
                vids = np.array([m.vid for m in members if m.vid not in refused], dtype=np.intp)
                self.crews.append((crew, vids))
                self._crew_of.update({int(vid): crew for vid in vids})
        self._pending: dict[int, int] = {}
        """Outcomes decided between checks (an escape that finds no path), by vehicle."""
        self._packed: tuple[tuple[int, ...], np.ndarray, np.ndarray, np.ndarray, list[np.ndarray]] | None = None
        """Every crew's maps packed into one flat array for the compiled loop (with each
        map's start and shape), by the maps' identities."""
        self._plain: _Guided | None = None
        """The compiled loop's arrays for a batch with no crew (made once for its size)."""
        self._w = _Working(
            ids=np.arange(n),
            state=state,
            known=sensed,
            active=model.active(sensed),
            model=model,
            fleet=fleet,
            gains=Gains.of([v.controller for v in self.vehicles]),
            altitude=np.array([v.scene.altitude for v in self.vehicles]),
            tolerance=np.array([v.scene.goal_tolerance for v in self.vehicles]),
            bounds=np.array([v.scene.bounds for v in self.vehicles], dtype=float),
            anchor=start[:, :2].copy(),
            xy_sum=np.zeros((n, 2)),
            force_sum=np.zeros((n, 2)),
            count=np.zeros(n, dtype=int),
            cycle_anchor=start[:, :2].copy(),
            cycle_xy_sum=np.zeros((n, 2)),
            cycle_count=np.zeros(n, dtype=int),
            cycle_goal_distance=np.hypot(*(start[:, :2] - model.goal).T),
            escape_dir=np.zeros((n, 2)),
            escape_from=np.zeros((n, 2)),
            escape_start=np.full(n, -np.inf),
            escapes=np.zeros(n, dtype=int),
            path_length=np.zeros(n),
            min_clearance=np.full(n, np.inf),
            min_tilt_cos=np.ones(n),
            governed=np.array([get_planner(v.planner).governed for v in self.vehicles], dtype=bool),
            stop_margin=np.array([v.params.stop_margin for v in self.vehicles]),
            brake=np.array([v.params.brake for v in self.vehicles]),
            speed_cap=np.array([_top_speed(v.params) for v in self.vehicles]),
            a_cap=governor.TILT_SHARE * fleet.gravity * Gains.of([v.controller for v in self.vehicles]).tan_tilt,
        )
        self.outcome = np.zeros(n, dtype=int)
        self.end_tick = np.zeros(n, dtype=int)
        """The control period in which each vehicle ended."""
        self._ended = {name: getattr(self._w, name).copy() for name in _FIGURES}
        """Per-vehicle figures of the vehicles that ended, at their end."""
        self.final_state = state.copy()
        self._final_known = sensed.copy()
        self.events: list[list[Event]] = [[] for _ in range(n)]
        self._records: list[tuple[np.ndarray, np.ndarray]] = []
        refused = np.array([bool(why) for why in self.reasons])
        if refused.any():  # they end before the first step, where they stand
            for i in np.flatnonzero(refused):
                self.events[i].append(Event(0.0, "refused", (float(start[i, 0]), float(start[i, 1]))))
            self.outcome[refused] = _CODE[Outcome.REFUSED]
            self._end(refused)

    @property
    def t(self) -> float:
        """Simulated time, s."""
        return self._tick * self.params.control_dt

    @property
    def ticks(self) -> int:
        """Control periods flown."""
        return self._tick

    @property
    def steps(self) -> int:
        """Physics steps taken."""
        return self._tick * self.params.substeps

    @property
    def path_length(self) -> np.ndarray:
        """Horizontal distance flown by each vehicle, m, ``(N,)``."""
        return self._figure("path_length")

    @property
    def min_clearance(self) -> np.ndarray:
        """Smallest distance from each vehicle's body to an obstacle's surface, m, ``(N,)``."""
        return self._figure("min_clearance")

    @property
    def min_tilt_cos(self) -> np.ndarray:
        """Cosine of each vehicle's largest tilt so far, ``(N,)``."""
        return self._figure("min_tilt_cos")

    def _figure(self, name: str) -> np.ndarray:
        out = self._ended[name].copy()
        out[self._w.ids] = getattr(self._w, name)
        return out

    @property
    def running(self) -> bool:
        return len(self._w.ids) > 0

    def outcomes(self) -> list[Outcome]:
        return [_CODES[c] for c in self.outcome]

    def run(self) -> list[RunResult]:
        """Step until every vehicle has ended; the results in the vehicles' order."""
        while self.running:
            self.advance(1 << 30)
        return self.results()

    def step(self) -> None:
        """One control period for every running vehicle."""
        self.advance(1)

    def advance(self, periods: int) -> int:
        """Up to ``periods`` control periods for every running vehicle (fewer if every
        vehicle ends first); returns how many were flown. Every planner's vehicles fly
        in one compiled loop (:func:`_periods`; the crews hand it their maps and modes as
        arrays, :meth:`~apf_viz.planning.planner.Crew.compiled`) that hands the batch
        back to Python only for a full buffer of samples or an event: a saturated rotor,
        an outcome, a stall or a limit cycle, or a guided vehicle's change of mode (a
        new obstacle for its map, an escape begun or left). Those periods, and every
        period while an outcome is pending or a crew cannot hand its arrays (a map not
        yet its own after an edit), fly in Python and numpy (:meth:`_step_python`).
        Both give the same trajectories to the bit (the tests compare them)."""
        done = 0
        while done < periods and self.running:
            guided = None if self._pending else self._guided()
            if guided is None:  # an outcome decided between checks, or a crew that needs its period in Python
                self._step_python()
                done += 1
                continue
            flown, front = self._compiled(periods - done, guided)
            done += flown
            if front is _WHOLE:  # the compiled loop left this period to Python whole
                self._step_python()
                done += 1
            elif front is not None:  # it flew the period to its checks: Python decides
                self._back(*front)
                done += 1
        return done

    def _guided(self) -> _Guided | None:
        """The crews' :class:`~apf_viz.planning.planner.Compiled` arrays for the running
        rows, gathered over the batch; None if a crew cannot hand them now."""
        w = self._w
        if not self.crews:  # every row flies its field: the same arrays each time (the loop writes none it reads)
            if self._plain is None or len(self._plain.rows.steering) != len(w.ids):
                self._plain = self._packed_for(Compiled.empty(len(w.ids)), [], [])
            return self._plain
        rows_of = Compiled.empty(len(w.ids))
        parts: list[tuple[Crew, list[int], np.ndarray, Compiled]] = []
        row_of = {vid: row for row, vid in enumerate(w.ids.tolist())}
        maps: dict[int, int] = {}  # every crew's maps, by identity: index in ``fields``
        fields: list[np.ndarray] = []
        for crew, vids in self.crews:
            rows = np.array([row_of[vid] for vid in vids.tolist() if vid in row_of], dtype=np.intp)
            if not len(rows):
                continue
            ids = w.ids[rows].tolist()
            c = crew.compiled(ids)
            if c is None:
                return None
            for name in Compiled.ROWS:
                getattr(rows_of, name)[rows] = getattr(c, name)
            index = np.empty(len(c.maps), dtype=np.int64)  # the crew's maps among all
            for j, f in enumerate(c.maps):
                if id(f) not in maps:
                    maps[id(f)] = len(fields)
                    fields.append(f)
                index[j] = maps[id(f)]
            flies = c.map_of >= 0
            rows_of.map_of[rows[flies]] = index[c.map_of[flies]]
            parts.append((crew, ids, rows, c))
        return self._packed_for(rows_of, parts, fields)

    def _packed_for(self, rows: Compiled, parts: list[tuple[Crew, list[int], np.ndarray, Compiled]],
                    fields: list[np.ndarray]) -> _Guided:  # fmt: skip
        """:class:`_Guided` of ``rows`` (their :attr:`Compiled.map_of` indexing
        ``fields``): the maps packed flat, each row's start and shape in them."""
        key = tuple(id(f) for f in fields)
        if self._packed is None or self._packed[0] != key:  # packed anew only when a map is solved again
            flat = np.concatenate([f.ravel() for f in fields]) if fields else _NO_MAP
            starts = np.cumsum([0] + [f.size for f in fields])[:-1].astype(np.int64)
            shapes = np.array([f.shape for f in fields], dtype=np.int64).reshape(len(fields), 2)
            self._packed = (key, flat, starts, shapes, fields)  # the fields kept: their ids stay theirs
        _, flat, starts, shapes, _ = self._packed
        mapped = rows.map_of >= 0
        offset = np.zeros(len(rows.map_of), dtype=np.int64)
        shape = np.full((len(rows.map_of), 2), 2, dtype=np.int64)
        offset[mapped], shape[mapped] = starts[rows.map_of[mapped]], shapes[rows.map_of[mapped]]
        return _Guided(rows, parts, flat, offset, shape)

    def _compiled(self, periods: int, guided: _Guided) -> tuple[int, Any]:
        """Run :func:`_periods` for at most ``periods`` periods: the periods it flew whole,
        and None (it flew them all), :data:`_WHOLE` (the next period needs Python from its
        start) or the next period's results up to its checks (for :meth:`_back`)."""
        w, p, model, fleet, gains = self._w, self.params, self._w.model, self._w.fleet, self._w.gains
        g = guided.rows
        n, m = len(w.ids), model.obstacle_radii.shape[1]
        xy, vel = np.empty((n, 2)), np.empty((n, 2))
        potential, out, surface = np.empty(n), np.empty((5, n, 2)), np.empty((n, m))
        force, u, w2, rotors = np.empty((n, 2)), np.empty((n, 4)), np.empty((n, 4)), np.empty((n, 4))
        saturated, clearance, tilt_cos = np.zeros(n, dtype=np.bool_), np.empty(n), np.empty(n)
        pushing, code = np.zeros(n, dtype=np.bool_), np.zeros(n, dtype=np.int64)
        stalled, cycling = np.zeros(n, dtype=np.bool_), np.zeros(n, dtype=np.bool_)
        records = np.empty((min(_RECORDS, periods // p.record_every + 1), n, len(COLUMNS)))
        chunks = _chunks(n)
        wide = chunks > 1 and _PACE.wide()
        started = time.perf_counter()
        flown, status, recorded = (_periods_wide if wide else _periods)(
            chunks if wide else 1, periods, self._tick, p.record_every, p.control_dt, p.t_max, p.substeps, p.dt,
            model.goal, model.k_a, model.d_l, model.damping, model.disc_centres, model.disc_radii, w.active,
            model.obstacle_valid, model.rep_quadratic, model.rep_linear, model.d_o, m, model.sensing_range, w.known,
            model.virtual_parents, model.virtual_valid,
            w.state, w.altitude, fleet.mass, fleet.gravity, fleet.inertia, fleet.mixer, fleet.mixer_inv,
            fleet.speed_min, fleet.speed_max, fleet.body_radius, gains.tan_tilt, gains.kp_z, gains.kd_z, gains.kp_att,
            gains.kd_att, gains.kp_yaw, gains.kd_yaw,
            w.escape_start, w.escape_from, w.escape_dir, p.escape_timeout, p.escape_distance, p.escape_force,
            w.tolerance, w.bounds, self._flip_cos, p.altitude_band, w.anchor, w.xy_sum, w.force_sum, w.count,
            p.stall_radius, p.stall_samples, p.stall_force, w.cycle_anchor, w.cycle_xy_sum, w.cycle_count,
            w.cycle_goal_distance, p.cycle_radius, p.cycle_samples, p.cycle_progress, _OUTCOME_CODES,
            w.min_clearance, w.min_tilt_cos, w.path_length, records,
            xy, vel, potential, out, surface, force, u, w2, rotors, saturated, clearance, tilt_cos, pushing, code,
            stalled, cycling,
            w.governed, w.known & model.obstacle_valid, model.obstacle_centres, model.obstacle_radii, w.stop_margin,
            w.brake, w.speed_cap, w.a_cap, governor.GAMMA, governor.PASSES, np.empty((n, 2)),
            g.steering, g.law, g.leave_at, g.watches, g.edge_guard, g.patience, g.best_distance, g.best_time,
            guided.fields, guided.offset, guided.shape, g.origin, g.cell, g.pulled, g.pulled_potential,
        )  # fmt: skip
        if chunks > 1:
            _PACE.timed(wide, flown, n, time.perf_counter() - started)
        for crew, ids, rows, c in guided.parts:  # the crews' figures back, before Python decides anything
            for name in Compiled.WRITTEN:
                getattr(c, name)[:] = getattr(g, name)[rows]
            crew.flown(ids, c)
        self._tick += flown
        if recorded:
            ids = w.ids.copy()
            self._records.extend((ids, records[k]) for k in range(recorded))
        if status == _ALL_FLOWN:
            return flown, None
        if status == _NEEDS_PYTHON:
            return flown, _WHOLE
        ev = FieldSums(potential, out[0], out[1], out[2], out[3], out[4], surface)
        return flown, (w, xy, ev, force, rotors, clearance, code, stalled, cycling)

    def _step_python(self) -> None:
        """One control period, in Python and numpy: the whole batch, crews and governor
        included."""
        w, p = self._w, self.params
        state = w.state
        xy, vel_xy = state[:, S.XY].copy(), state[:, S.VXY]

        # Where each vehicle stands, and the field there (one compiled pass over the
        # discs; the discs that count follow what is sensed now, below).
        ev = field_sums(w.model, xy, vel_xy, w.active)
        surface = ev.surface
        clearance = surface.min(axis=1, initial=np.inf) - w.fleet.body_radius
        tilt_cos = np.cos(state[:, S.ROLL]) * np.cos(state[:, S.PITCH])
        np.minimum(w.min_clearance, clearance, out=w.min_clearance)
        np.minimum(w.min_tilt_cos, tilt_cos, out=w.min_tilt_cos)

        # Sense, plan, control.
        seen = surface <= w.model.sensing_range[:, None]
        if (seen > w.known).any():  # something new: the active discs change
            w.known |= seen
            w.active = w.model.active(w.known)
            ev = field_sums(w.model, xy, vel_xy, w.active)
        if self.crews:
            self._steer(w, xy, vel_xy, ev)
        force = ev.total
        t = self.t
        pushing = t - w.escape_start < p.escape_timeout
        if pushing.any():
            away = xy - w.escape_from
            pushing &= np.hypot(away[:, 0], away[:, 1]) < p.escape_distance
            force = force + (p.escape_force * pushing)[:, None] * w.escape_dir
        if w.governed.any():
            force = governor.govern(w.governed, force, xy, vel_xy, w.model.obstacle_centres, w.model.obstacle_radii,
                                    w.known & w.model.obstacle_valid, w.bounds, mass=w.fleet.mass,
                                    body=w.fleet.body_radius, margin=w.stop_margin, brake=w.brake,
                                    speed_cap=w.speed_cap, a_cap=w.a_cap)  # fmt: skip
        rotors = control(state, force, w.altitude, w.fleet, w.gains)
        code, stalled, cycling = self._check_rows(w, xy, force, clearance, tilt_cos, pushing)
        self._back(w, xy, ev, force, rotors, clearance, code, stalled, cycling)

    def _back(self, w: _Working, xy: np.ndarray, ev: FieldSums, force: np.ndarray, rotors: np.ndarray,
              clearance: np.ndarray, code: np.ndarray, stalled: np.ndarray, cycling: np.ndarray) -> None:  # fmt: skip
        """The rest of a control period once its checks have run: the stalls told apart
        and the outcomes decided, the sample recorded, the vehicles that ended taken
        out, the physics steps for the others."""
        p = self.params
        ended = self._decide(w, xy, code, stalled, cycling)
        any_ended = ended.any()
        if any_ended or self._tick % p.record_every == 0:
            self._record(w, ev, force, rotors, clearance, ended)
        if any_ended:
            self._end(ended)
            w = self._w
            if not len(w.ids):
                return
            rotors, xy = rotors[~ended], xy[~ended]
        quadrotor.step(w.state, rotors, w.fleet, p.dt, p.substeps)
        moved = w.state[:, S.XY] - xy
        w.path_length += np.sqrt(moved[:, 0] * moved[:, 0] + moved[:, 1] * moved[:, 1])  # as the compiled loop adds it
        self._tick += 1

    def _steer(self, w: _Working, xy: np.ndarray, vel_xy: np.ndarray, ev: FieldSums) -> None:
        """Each crew's control period for its running vehicles: the traps its own tests
        find, and the rows it steers (their pull in place of the attraction and the
        repulsion, the damping kept, and its potential)."""
        t = self.t
        row_of = {int(vid): row for row, vid in enumerate(w.ids)}
        for crew, vids in self.crews:
            rows = np.array([row_of[vid] for vid in vids.tolist() if vid in row_of], dtype=np.intp)
            if not len(rows):
                continue
            ids = w.ids[rows].tolist()
            free = [k for k, vid in enumerate(ids) if vid not in self._pending]
            for vid, why in crew.check([ids[k] for k in free], xy[rows[free]], vel_xy[rows[free]], t):
                row = row_of[vid]
                code = self._react(w, row, vid, crew, xy[row], why)
                if code and vid not in self._pending:  # decided between checks: applied at this period's check
                    self._pending[vid] = code
            known = [w.known[row, : len(self.vehicles[vid].scene.obstacles)]
                     for row, vid in zip(rows, ids, strict=True)]  # fmt: skip
            steered = crew.steer(ids, xy[rows], vel_xy[rows], known, t)
            if steered is None:
                continue
            for vid in steered.lost:
                if vid not in self._pending:
                    self._no_path(vid, xy[row_of[vid]])
            flying = rows[steered.flies]
            ev.attraction[flying] = steered.force[steered.flies]
            ev.repulsion[flying] = 0.0
            ev.virtual[flying] = 0.0
            ev.total[flying] = ev.attraction[flying] + ev.repulsion[flying] + ev.virtual[flying] + ev.damping[flying]
            ev.potential[flying] = steered.potential[steered.flies]

    def _react(self, w: _Working, row: int, vid: int, crew: Crew | None, where: np.ndarray, why: str) -> int:
        """Row ``row`` (vehicle ``vid``) is trapped at ``where`` by ``why``: what its
        planner's crew says it does (:class:`~apf_viz.planning.planner.Reaction`) is done.
        Returns the outcome's code (0: it flies on)."""
        reaction = (
            crew.trapped(vid, where, w.known[row, : len(self.vehicles[vid].scene.obstacles)], self.t, why)
            if crew is not None
            else Reaction.ENDS
        )
        here = (float(where[0]), float(where[1]))
        if reaction is Reaction.ENDS:
            self.events[vid].append(Event(self.t, why, here))
            return _CODE[Outcome.LOCAL_MINIMUM]
        if reaction is Reaction.FLIES_ON:
            _restart_window(w, row, w.state[row, S.XY].copy())
            return 0
        self.events[vid].append(Event(self.t, ESCAPE_EVENT, here))
        _restart_window(w, row, w.state[row, S.XY].copy())
        _restart_cycle(w, row, w.state[row, S.XY].copy(), float(np.hypot(*(where - w.model.goal[row]))))
        if reaction is Reaction.NO_PATH:
            return self._no_path(vid, where)
        return 0

    def _no_path(self, vid: int, where: np.ndarray) -> int:
        self.events[vid].append(Event(self.t, "no_path", (float(where[0]), float(where[1]))))
        self._pending[vid] = _CODE[Outcome.NO_PATH]
        return _CODE[Outcome.NO_PATH]

    def _trapped(self, w: _Working, row: int, where: np.ndarray, kind: str) -> int:
        """Row ``row`` is trapped at ``where`` (``kind``: ``local_minimum`` or
        ``limit_cycle``): the run ends there as ``local_minimum``, or the vehicle's
        planner does what its crew says (:meth:`_react`)."""
        vid = int(w.ids[row])
        return self._react(w, row, vid, self._crew_of.get(vid), where, kind)

    def _check_rows(
        self,
        w: _Working,
        xy: np.ndarray,
        force: np.ndarray,
        clearance: np.ndarray,
        tilt_cos: np.ndarray,
        pushing: np.ndarray,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The outcomes reached at this instant (codes, 0 for none), and which rows have
        stalled and which are cycling; updates the stall and limit-cycle windows."""
        p = self.params
        n = len(xy)
        code, stalled, cycling = np.zeros(n, dtype=np.int64), np.zeros(n, dtype=np.bool_), np.zeros(n, dtype=np.bool_)
        _check_rows(
            xy, w.model.goal, w.tolerance, w.bounds, clearance, tilt_cos, self._flip_cos, w.state, w.state[:, S.Z],
            w.altitude,
            p.altitude_band, self.t >= p.t_max, force, pushing,
            w.anchor, w.xy_sum, w.force_sum, w.count, p.stall_radius, p.stall_samples, p.stall_force,
            w.cycle_anchor, w.cycle_xy_sum, w.cycle_count, w.cycle_goal_distance, p.cycle_radius, p.cycle_samples,
            p.cycle_progress, _OUTCOME_CODES, code, stalled, cycling, 0, n,
        )  # fmt: skip
        return code, stalled, cycling

    def _decide(
        self, w: _Working, xy: np.ndarray, code: np.ndarray, stalled: np.ndarray, cycling: np.ndarray
    ) -> np.ndarray:
        """Each stall told apart, each limit cycle made a trap, the outcomes decided
        between checks applied. Returns which rows of the working set have ended."""
        for row in np.flatnonzero(stalled) if stalled.any() else ():
            code[row] = self._classify_stall(w, int(row), xy[row], w.xy_sum[row] / w.count[row])
        for row in np.flatnonzero(cycling & (code == 0)) if cycling.any() else ():  # a limit cycle: a trap
            code[row] = self._trapped(w, int(row), w.cycle_xy_sum[row] / w.cycle_count[row], "limit_cycle")
        if self._pending:  # every row's entry is taken: an outcome decided otherwise this tick wins
            for row, vid in enumerate(w.ids.tolist()):
                pending = self._pending.pop(vid, 0)
                if code[row] == 0:
                    code[row] = pending
        self.outcome[w.ids] = code
        return code != 0

    def _classify_stall(self, w: _Working, row: int, xy: np.ndarray, centre: np.ndarray) -> int:
        """The outcome of the stall of working row ``row`` (now at ``xy``, on average at
        ``centre`` while stalled): a local minimum (the code of ``local_minimum``, or what
        :meth:`_trapped` makes of it), or 0 and, on a saddle, a push off it.

        From the centre the potential is descended on polar grids of ``stall_radius``
        (12 rings of 32 directions), each centred on the lowest point of the last,
        until the centre of a grid is its lowest point: that is the equilibrium the
        vehicle was circling, a local minimum (this holds at a kink of the potential
        too, where a finite-difference curvature would not). If the descent goes on for
        more than ``4 stall_radius`` there is no minimum near: the stall was on a saddle
        (an unstable equilibrium) and the vehicle is pushed along the descent's first
        step, as any disturbance would push it. Of points equally low, the one furthest
        left of the goal direction wins: at an exactly symmetric saddle the push turns
        left, whatever the scene's orientation. A descent that ends at the goal is a
        slow final approach, not a stall: next to the goal the equilibrium is found
        again on a grid 12 times finer, and only one within the goal's tolerance is the
        goal; one outside it holds the vehicle short of the goal, a local minimum. After
        ``max_escapes`` pushes near one place a further stall counts as a minimum.
        """
        p = self.params
        vid = int(w.ids[row])
        model = w.model.take([row])
        known = w.known[row : row + 1]
        goal = w.model.goal[row]
        heading = goal - centre
        heading = heading / max(float(np.hypot(*heading)), 1e-12)
        left = math.atan2(heading[1], heading[0]) + math.pi / 2
        angles = left + np.arange(32) * (2 * math.pi / 32)
        dirs = np.stack([np.cos(angles), np.sin(angles)], axis=1)
        offsets = (p.stall_radius * np.linspace(0.0, 1.0, 13)[:, None, None] * dirs[None]).reshape(-1, 2)[31:]

        point, minimum, first = self._descend(model, known, centre, heading, offsets, 4 * p.stall_radius)

        if minimum and np.hypot(*(point - goal)) <= w.tolerance[row] + p.stall_radius / 12:
            # Next to the goal: find the equilibrium on a grid 12 times finer. Inside the
            # tolerance it is the goal (a slow final approach, not a stall); outside it,
            # the vehicle is held short of the goal in a local minimum.
            point = self._descend(model, known, point, heading, offsets / 12, 4 * p.stall_radius / 12)[0]
            if np.hypot(*(point - goal)) <= w.tolerance[row]:
                _restart_window(w, row, xy)
                return 0
        if np.hypot(*(centre - w.escape_from[row])) > 2 * p.stall_radius + p.escape_distance:
            w.escapes[row] = 0  # a new place: a fresh allowance of pushes
        if minimum or first is None or w.escapes[row] >= p.max_escapes:
            return self._trapped(w, row, point if minimum else centre, "local_minimum")
        w.escape_dir[row] = first
        w.escape_from[row] = xy
        w.escape_start[row] = self.t
        w.escapes[row] += 1
        _restart_window(w, row, xy)
        self.events[vid].append(
            Event(self.t, "saddle_escape", (float(xy[0]), float(xy[1])), (float(first[0]), float(first[1])))
        )
        return 0

    @staticmethod
    def _descend(
        model: FieldModel, known: np.ndarray, centre: np.ndarray, heading: np.ndarray, offsets: np.ndarray, reach: float
    ) -> tuple[np.ndarray, bool, np.ndarray | None]:
        """Descend the potential from ``centre`` on the polar grid ``offsets`` (its
        centre first, then its rings), each grid centred on the lowest point of the
        last, until a grid's centre is its lowest point (a minimum) or the descent has
        gone ``reach``, m, from ``centre``. Of points equally low, the one furthest left
        of ``heading`` wins. Returns the last point, whether it is a minimum, and the
        unit direction of the first step (``None`` if there was none)."""
        point, first = centre, None
        while np.hypot(*(point - centre)) <= reach:
            grid = point + offsets
            u = potentials(model, grid, known)
            ties = np.flatnonzero(u <= u.min() + 1e-9 * (1.0 + float(np.abs(u).max())))
            if ties[0] == 0:
                return point, True, first
            lefts = heading[0] * offsets[ties, 1] - heading[1] * offsets[ties, 0]
            point = grid[ties[int(np.argmax(lefts))]]
            if first is None:
                first = (point - centre) / np.hypot(*(point - centre))
        return point, False, first

    def _record(
        self,
        w: _Working,
        ev: FieldSums,
        force: np.ndarray,
        rotors: np.ndarray,
        clearance: np.ndarray,
        ended: np.ndarray,
    ) -> None:
        s = w.state
        rows = np.empty((len(w.ids), len(COLUMNS)))
        rows[:, Col.t] = self.t
        rows[:, trajectory.POSITION] = s[:, S.POS]
        rows[:, trajectory.VELOCITY] = s[:, S.VEL]
        rows[:, trajectory.EULER] = np.degrees(s[:, S.EULER])
        rows[:, trajectory.RATES] = s[:, S.RATES]
        rows[:, trajectory.ROTORS] = rotors
        rows[:, trajectory.F_ATT] = ev.attraction
        rows[:, trajectory.F_REP] = ev.repulsion
        rows[:, trajectory.F_VIRTUAL] = ev.virtual
        rows[:, trajectory.F_DAMP] = ev.damping
        rows[:, trajectory.F] = force
        rows[:, Col.potential] = ev.potential
        rows[:, Col.clearance] = clearance
        if self._tick % self.params.record_every == 0:
            self._records.append((w.ids.copy(), rows))
        else:  # an end between samples: keep the last row of the vehicles that ended
            self._records.append((w.ids[ended], rows[ended]))

    def _end(self, ended: np.ndarray) -> None:
        w = self._w
        ids = w.ids[ended]
        self.end_tick[ids] = self._tick
        self.final_state[ids] = w.state[ended]
        self._final_known[ids] = w.known[ended]
        for name in _FIGURES:
            self._ended[name][ids] = getattr(w, name)[ended]
        self._w = w.take(~ended)

    def snapshot_state(self) -> np.ndarray:
        """States of all vehicles ``(N, 12)``: running ones now, ended ones at their end."""
        out = self.final_state.copy()
        out[self._w.ids] = self._w.state
        return out

    def guidance(self, i: int) -> Guidance | None:
        """What vehicle ``i``'s navigation is doing (``harmonic``, ``escape``), at its
        position now or at its end; None for a planner that keeps none."""
        crew = self._crew_of.get(i)
        if crew is None:
            return None
        rows = np.flatnonzero(self._w.ids == i)
        state = self._w.state[rows.item()] if rows.size else self.final_state[i]  # one row, not a copy of all
        return crew.guidance(i, state[S.XY])

    def crew(self, i: int) -> Crew | None:
        """The :class:`~apf_viz.planning.planner.Crew` that holds vehicle ``i`` (None: its
        planner keeps no per-vehicle state)."""
        return self._crew_of.get(i)

    def mode(self, i: int) -> State | None:
        """Vehicle ``i``'s navigation mode, to resume it in a later simulation (``modes``)."""
        crew = self._crew_of.get(i)
        return crew.mode(i) if crew is not None else None

    def set_clock(self, offset: float) -> None:
        """This simulation began ``offset`` s into its flight (a segment of a flight edited
        mid-way): the times its planners give in words are the flight's."""
        for crew, _ in self.crews:
            crew.set_clock(offset)

    def known(self) -> np.ndarray:
        """Which obstacles each vehicle has sensed ``(N, M)``: running vehicles now,
        ended ones at their end."""
        out = self._final_known.copy()
        out[self._w.ids] = self._w.known
        return out

    def results(self) -> list[RunResult]:
        """Results of every vehicle (those still running are reported as running)."""
        state = self.snapshot_state()
        per_vehicle: list[list[np.ndarray]] = [[] for _ in self.vehicles]
        for ids, rows in self._records:
            for i, row in zip(ids, rows, strict=True):
                per_vehicle[i].append(row)
        ticks = self.end_tick.copy()
        ticks[self._w.ids] = self._tick
        tilt = np.degrees(np.arccos(np.clip(self.min_tilt_cos, -1.0, 1.0)))
        path_length, min_clearance = self.path_length, self.min_clearance
        out = []
        for i, v in enumerate(self.vehicles):
            out.append(
                RunResult(
                    vehicle=v,
                    outcome=_CODES[self.outcome[i]],
                    time_s=int(ticks[i]) * self.params.control_dt,
                    steps=int(ticks[i]) * self.params.substeps,
                    path_length_m=float(path_length[i]),
                    min_clearance_m=float(min_clearance[i]),
                    max_tilt_deg=float(tilt[i]),
                    final_position=(float(state[i, S.X]), float(state[i, S.Y]), float(state[i, S.Z])),
                    trajectory=np.array(per_vehicle[i]).reshape(-1, len(COLUMNS)),
                    events=tuple(self.events[i]),
                    reason=self.reasons[i],
                )
            )
        return out


@dataclass
class _Guided:
    """The crews' :class:`~apf_viz.planning.planner.Compiled` gathered over the running
    rows (rows of no crew fly their field and watch nothing; :attr:`Compiled.map_of`
    indexes every crew's maps together), with where each crew's rows came from, and
    the maps packed for the loop."""

    rows: Compiled
    parts: list[tuple[Crew, list[int], np.ndarray, Compiled]]
    """``(crew, its vehicles, their rows, its Compiled)``."""
    fields: np.ndarray
    """Every map's nodes, flat, float: row ``k``'s map is ``fields[offset[k]:]`` in
    ``shape[k]`` nodes (rows, columns), C order."""
    offset: np.ndarray
    shape: np.ndarray


_NO_MAP = np.zeros(4)
""":attr:`_Guided.fields` when no row flies by a map (the loop reads none)."""


_FIGURES = ("path_length", "min_clearance", "min_tilt_cos")
"""Per-vehicle figures of :class:`_Working` that :class:`Simulation` reports."""


_OUTCOME_CODES = np.array([_CODE[o] for o in (Outcome.GOAL, Outcome.TIMEOUT, Outcome.OUT_OF_BOUNDS, Outcome.COLLISION,
                                                Outcome.DIVERGED)], dtype=np.int64)  # fmt: skip
"""The codes :func:`_check_rows` writes, in the order its checks override one another."""


@numba.njit(cache=True, nogil=True)
def _check_rows(xy, goal, tolerance, bounds, clearance, tilt_cos, flip_cos, state, z, altitude, band, t_over, force,
                pushing, anchor, xy_sum, force_sum, count, stall_radius, stall_samples, stall_force, cycle_anchor,
                cycle_xy_sum, cycle_count, cycle_goal_distance, cycle_radius, cycle_samples, cycle_progress, codes,
                code, stalled, cycling, lo, hi):  # fmt: skip
    """The checks of :meth:`Simulation._check` for each running vehicle, in one compiled
    loop: the outcome reached now (``code``; 0 if none, a later check overriding an
    earlier one: goal, timeout, out of bounds, collision, diverged), the stall window
    (``stalled``: still, with a small mean force, for ``stall_samples``: to be
    classified) and the limit-cycle window (``cycling``: within ``cycle_radius`` for
    ``cycle_samples`` without coming ``cycle_progress`` nearer the goal). Vehicles ``lo``
    to ``hi - 1``."""
    goal_code, timeout_code, out_code, collision_code, diverged_code = codes[0], codes[1], codes[2], codes[3], codes[4]
    for i in range(lo, hi):
        x, y = xy[i, 0], xy[i, 1]
        gx, gy = x - goal[i, 0], y - goal[i, 1]
        goal_distance = math.sqrt(gx * gx + gy * gy)
        c = goal_code if goal_distance <= tolerance[i] else 0
        if t_over and c == 0:
            c = timeout_code
        if x < bounds[i, 0] or x > bounds[i, 1] or y < bounds[i, 2] or y > bounds[i, 3]:
            c = out_code
        if clearance[i] < 0:
            c = collision_code
        finite = True
        for j in range(state.shape[1]):
            finite = finite and math.isfinite(state[i, j])
        if not finite or tilt_cos[i] < flip_cos or abs(z[i] - altitude[i]) > band:
            c = diverged_code
        code[i] = c

        # Stall: within stall_radius of one point for stall_samples, a small mean force.
        ax, ay = x - anchor[i, 0], y - anchor[i, 1]
        if ax * ax + ay * ay > stall_radius * stall_radius:
            anchor[i, 0], anchor[i, 1] = x, y
            xy_sum[i, 0] = xy_sum[i, 1] = force_sum[i, 0] = force_sum[i, 1] = 0.0
            count[i] = 0
        xy_sum[i, 0] += x
        xy_sum[i, 1] += y
        force_sum[i, 0] += force[i, 0]
        force_sum[i, 1] += force[i, 1]
        count[i] += 1
        if count[i] > stall_samples and c == 0 and not pushing[i]:
            fx, fy = force_sum[i, 0], force_sum[i, 1]
            stalled[i] = math.sqrt(fx * fx + fy * fy) / count[i] < stall_force

        # Limit cycle: within cycle_radius for cycle_samples, no nearer the goal.
        cx, cy = x - cycle_anchor[i, 0], y - cycle_anchor[i, 1]
        if cx * cx + cy * cy > cycle_radius * cycle_radius:
            cycle_anchor[i, 0], cycle_anchor[i, 1] = x, y
            cycle_xy_sum[i, 0] = cycle_xy_sum[i, 1] = 0.0
            cycle_count[i] = 0
            cycle_goal_distance[i] = goal_distance
        cycle_xy_sum[i, 0] += x
        cycle_xy_sum[i, 1] += y
        cycle_count[i] += 1
        if cycle_count[i] > cycle_samples:
            if c == 0 and not pushing[i] and goal_distance > cycle_goal_distance[i] - cycle_progress:
                cycling[i] = True
            else:  # nearer the goal, or pushed: a fresh window from here
                cycle_anchor[i, 0], cycle_anchor[i, 1] = x, y
                cycle_xy_sum[i, 0] = cycle_xy_sum[i, 1] = 0.0
                cycle_count[i] = 0
                cycle_goal_distance[i] = goal_distance


_ALL_FLOWN, _FRONT, _NEEDS_PYTHON = 0, 1, 2
"""What :func:`_periods` returns with the periods it flew: it flew them all; it flew
the next one to its checks (Python decides the rest, :meth:`Simulation._back`); the
next one needs Python from its start (something newly sensed, a saturated rotor)."""
_WHOLE = object()
_RECORDS = 32
"""Samples :func:`_periods` records before it hands them to Python."""


def _periods_py(chunks, periods, tick, record_every, control_dt, t_max, substeps, dt,
                  goal, k_a, d_l, damping, centres, radii, active, valid, quadratic, linear, d_o, m, sensing_range,
                  known, parents, virtual_valid,
                  state, altitude, mass, gravity, inertia, mixer, mixer_inv, speed_min, speed_max, body_radius,
                  tan_tilt, kp_z, kd_z, kp_att, kd_att, kp_yaw, kd_yaw,
                  escape_start, escape_from, escape_dir, escape_timeout, escape_distance, escape_force,
                  tolerance, bounds, flip_cos, altitude_band, anchor, xy_sum, force_sum, count, stall_radius,
                  stall_samples, stall_force, cycle_anchor, cycle_xy_sum, cycle_count, cycle_goal_distance,
                  cycle_radius, cycle_samples, cycle_progress, codes,
                  min_clearance, min_tilt_cos, path_length, records,
                  xy, vel, potential, out, surface, force, u, w2, rotors, saturated, clearance, tilt_cos, pushing,
                  code, stalled, cycling,
                  governed, counted, obstacle_centres, obstacle_radii, stop_margin, brake, speed_cap, a_cap, gamma,
                  passes, governed_force,
                  steering, law, leave_at, watches, edge_guard, patience, best_distance, best_time,
                  fields, offset, shape, origin, cell, pulled, pulled_potential):  # fmt: skip
    """Up to ``periods`` control periods of :meth:`Simulation._step_python`, in one
    compiled loop and in the same operations: the field (:func:`~apf_viz.planning.model.field_sums`),
    the sensing (a vehicle that senses a new obstacle counts its discs anew, as
    :meth:`~apf_viz.planning.model.FieldModel.active` does), the guided rows' map pull
    (:func:`~apf_viz.planning.guides.map_pull`) and watch, a saddle's push, the speed
    governor (:func:`~apf_viz.planning.governor.govern`), the controller, the checks,
    the physics steps, the path flown, and the samples recorded (into ``records`` ``(K,
    N, columns)``, as :meth:`Simulation._record` records them).

    Returns ``(flown, status, recorded)``: the periods flown whole; :data:`_ALL_FLOWN`
    (all of them, or as many as filled ``records``), :data:`_FRONT` (the next period was
    flown to its checks, whose results are in the output arrays: an outcome, a stall or a
    limit cycle for Python to decide) or :data:`_NEEDS_PYTHON` (the next period saturates
    a rotor or changes a guided row's mode, and nothing of it has been done but the
    sensing); and the samples in ``records``."""
    n = state.shape[0]
    recorded = 0
    # Each chunk of rows its own scratch: the chunks run at once in the wide kernel.
    control_cols, physics_cols = np.empty((chunks, CONTROL_COLUMNS, 32)), np.empty((chunks, PHYSICS_COLUMNS, 32))
    cut = np.arange(chunks + 1) * n // chunks  # chunk c is the rows cut[c]:cut[c + 1]
    for flown in range(periods):
        t = (tick + flown) * control_dt
        for c in prange(chunks):
            lo, hi = cut[c], cut[c + 1]
            for i in range(lo, hi):
                xy[i, 0], xy[i, 1] = state[i, _X], state[i, _Y]
                vel[i, 0], vel[i, 1] = state[i, _VX], state[i, _VY]
            field_sums_loop(xy, vel, goal, k_a, d_l, damping, centres, radii, active, valid, quadratic, linear, d_o,
                            m, potential, out, surface, lo, hi)  # fmt: skip
        for i in range(n):
            sensed = False
            for j in range(m):
                if surface[i, j] <= sensing_range[i] and not known[i, j]:
                    known[i, j] = sensed = True
            if sensed:  # its discs count anew, and its field is evaluated again
                for j in range(m):
                    active[i, j] = counted[i, j] = known[i, j] and valid[i, j]
                for v in range(parents.shape[1]):
                    a, b = parents[i, v, 0], parents[i, v, 1]
                    active[i, m + v] = virtual_valid[i, v] and active[i, a] and active[i, b]
                field_sums_loop(xy, vel, goal, k_a, d_l, damping, centres, radii, active, valid, quadratic,
                                linear, d_o, m, potential, out, surface, i, i + 1)  # fmt: skip
                if steering[i]:  # its map is to be solved again: the period is Python's
                    return flown, _NEEDS_PYTHON, recorded
            if watches[i]:  # on its field: the world's edge ahead, or no progress, is a trap for Python
                x, y, vx, vy = xy[i, 0], xy[i, 1], vel[i, 0], vel[i, 1]
                guard = edge_guard[i]
                if (
                    (x - bounds[i, 0] < guard and vx < 0)
                    or (bounds[i, 1] - x < guard and vx > 0)
                    or (y - bounds[i, 2] < guard and vy < 0)
                    or (bounds[i, 3] - y < guard and vy > 0)
                ):
                    return flown, _NEEDS_PYTHON, recorded
                d = math.hypot(x - goal[i, 0], y - goal[i, 1])
                if d < best_distance[i] - 1.0:
                    best_distance[i], best_time[i] = d, t
                if t - best_time[i] > patience[i]:
                    return flown, _NEEDS_PYTHON, recorded
            if steering[i]:  # its map's pull in place of the attraction and repulsion; the damping kept
                x, y = xy[i, 0], xy[i, 1]
                if math.hypot(x - goal[i, 0], y - goal[i, 1]) < leave_at[i]:
                    nearest = np.inf
                    for j in range(m):
                        if counted[i, j]:
                            nearest = min(nearest, surface[i, j])
                    if nearest > d_o[i]:  # out of every known obstacle's repulsion: the field again, Python's
                        return flown, _NEEDS_PYTHON, recorded
                fx, fy, pot = map_pull(law[i], fields, offset[i], shape[i, 0], shape[i, 1], origin[i, 0],
                                       origin[i, 1], cell[i], x, y, vel[i, 0], vel[i, 1], goal[i, 0], goal[i, 1],
                                       k_a[i], d_l[i], damping[i])  # fmt: skip
                pulled[i, 0], pulled[i, 1], pulled_potential[i] = fx, fy, pot
                out[0, i, 0], out[0, i, 1] = fx, fy
                out[1, i, 0] = out[1, i, 1] = out[2, i, 0] = out[2, i, 1] = 0.0
                for c in range(2):
                    out[4, i, c] = out[0, i, c] + out[1, i, c] + out[2, i, c] + out[3, i, c]
                potential[i] = pot
        for c in prange(chunks):
            for i in range(cut[c], cut[c + 1]):
                closest = np.inf
                for j in range(m):
                    closest = minimum(closest, surface[i, j])
                clearance[i] = closest - body_radius[i]
                tilt_cos[i] = math.cos(state[i, _ROLL]) * math.cos(state[i, _PITCH])
                force[i, 0], force[i, 1] = out[4, i, 0], out[4, i, 1]
                pushing[i] = t - escape_start[i] < escape_timeout
        any_pushing = False
        for i in range(n):
            any_pushing |= pushing[i]
        if any_pushing:  # as numpy adds the push: to every row, nothing where none pushes
            for i in range(n):
                if pushing[i]:
                    away = math.hypot(xy[i, 0] - escape_from[i, 0], xy[i, 1] - escape_from[i, 1])
                    pushing[i] = away < escape_distance
                push = escape_force * (1.0 if pushing[i] else 0.0)
                force[i, 0] = force[i, 0] + push * escape_dir[i, 0]
                force[i, 1] = force[i, 1] + push * escape_dir[i, 1]
        any_governed = False
        for i in range(n):
            any_governed |= governed[i]
        if any_governed:  # the speed governor (apf_viz.planning.governor.govern) on its rows
            govern_loop(governed, force, xy, vel, obstacle_centres, obstacle_radii, counted, bounds, mass,
                        body_radius, stop_margin, brake, speed_cap, a_cap, gamma, passes, governed_force)  # fmt: skip
            for i in range(n):
                force[i, 0], force[i, 1] = governed_force[i, 0], governed_force[i, 1]
        for c in prange(chunks):
            control_loop(control_cols[c], state, force, altitude, mass, gravity, inertia, mixer_inv, speed_min,
                         speed_max, tan_tilt, kp_z, kd_z, kp_att, kd_att, kp_yaw, kd_yaw, u, w2, rotors, saturated,
                         cut[c], cut[c + 1])  # fmt: skip
        for i in range(n):
            if saturated[i]:
                return flown, _NEEDS_PYTHON, recorded
        for c in prange(chunks):
            lo, hi = cut[c], cut[c + 1]
            for i in range(lo, hi):
                min_clearance[i] = minimum(min_clearance[i], clearance[i])
                min_tilt_cos[i] = minimum(min_tilt_cos[i], tilt_cos[i])
                code[i], stalled[i], cycling[i] = 0, False, False
            _check_rows(xy, goal, tolerance, bounds, clearance, tilt_cos, flip_cos, state, state[:, _Z], altitude,
                        altitude_band, t >= t_max, force, pushing, anchor, xy_sum, force_sum, count, stall_radius,
                        stall_samples, stall_force, cycle_anchor, cycle_xy_sum, cycle_count, cycle_goal_distance,
                        cycle_radius, cycle_samples, cycle_progress, codes, code, stalled, cycling, lo, hi)  # fmt: skip
        flagged = False
        for i in range(n):
            flagged |= code[i] != 0 or stalled[i] or cycling[i]
        if flagged:
            return flown, _FRONT, recorded
        if (tick + flown) % record_every == 0:
            for i in range(n):
                fill_row(records[recorded], i, t, state, rotors, out, force, potential, clearance)
            recorded += 1
        for c in prange(chunks):
            lo, hi = cut[c], cut[c + 1]
            integrate(physics_cols[c], state, rotors, mixer, mass, inertia, gravity, dt, substeps, lo, hi)
            for i in range(lo, hi):
                mx, my = state[i, _X] - xy[i, 0], state[i, _Y] - xy[i, 1]
                path_length[i] += math.sqrt(mx * mx + my * my)
        if recorded == records.shape[0]:
            return flown + 1, _ALL_FLOWN, recorded
    return periods, _ALL_FLOWN, recorded


def _renamed(fn: Any, name: str) -> Any:
    """``fn`` under another name. numba caches a compiled function under its name and
    line: compiled twice, with different options, it needs two names."""
    copy = types.FunctionType(fn.__code__, fn.__globals__, name, fn.__defaults__, fn.__closure__)
    copy.__qualname__, copy.__doc__, copy.__module__ = name, fn.__doc__, fn.__module__
    return copy


_periods = numba.njit(cache=True, nogil=True)(_periods_py)
""":func:`_periods_py` compiled, its chunks one after the other (few vehicles: no thread
is worth waking)."""
_periods_wide = numba.njit(cache=True, nogil=True, parallel=True)(_renamed(_periods_py, "_periods_wide"))
""":func:`_periods_py` compiled with its chunks on numba's threads (a big batch)."""
WIDE_ROWS = 256
"""Vehicles per thread below which a batch flies on one thread: a thread's wake-up and
join cost a few microseconds a phase, four phases a period."""


class _Pace:
    """Whether a big batch flies faster on numba's threads or on one, timed as it flies.
    The threads win on an idle machine (1,024 vehicles on 2 cores: 190-310 against 330
    us a period) and lose on a busy one (with another process busy on one of the 2
    cores, every phase waits for the thread that lost its core: 350-390 against 325-335
    us). Each way's wall time per vehicle-period is smoothed; the faster flies, and the
    other is timed again every :attr:`RETRY` calls, as the machine's load changes.
    Either way flies the same runs to the bit."""

    RETRY = 16
    """Every this many calls of the compiled loop, the slower way is timed again."""
    TIMED_PERIODS = 10
    """Calls of fewer periods are not timed (too short to tell the ways apart)."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._cost: dict[bool, float] = {}  # wall s per vehicle-period, smoothed: threads (True) or one
        self._calls = 0

    def wide(self) -> bool:
        """Should the next big batch fly on threads? Threads, then one, until both are
        timed; then the faster, and the other every :attr:`RETRY` calls."""
        with self._lock:
            self._calls += 1
            if len(self._cost) < 2:
                return True not in self._cost
            faster = self._cost[True] <= self._cost[False]
            return not faster if self._calls % self.RETRY == 0 else faster

    def timed(self, wide: bool, periods: int, vehicles: int, seconds: float) -> None:
        """A call of the compiled loop, on threads or not, flew ``periods`` periods of
        ``vehicles`` vehicles in ``seconds`` of wall time."""
        if periods < self.TIMED_PERIODS:
            return
        cost = seconds / (periods * vehicles)
        with self._lock:
            old = self._cost.get(wide)
            self._cost[wide] = cost if old is None else (old + cost) / 2


_PACE = _Pace()
"""The process's choice between threads and one thread for a big batch (:class:`_Pace`)."""


def _chunks(n: int) -> int:
    """The chunks a batch of ``n`` vehicles flies in: one per numba thread of the
    calling thread (:func:`numba.set_num_threads`), at least :data:`WIDE_ROWS` vehicles
    each. A smaller batch asks numba nothing (its threads start only when first asked)."""
    if n < 2 * WIDE_ROWS:  # a sweep's batches, for one (its workers, one per core, are its parallelism)
        return 1
    return min(numba.get_num_threads(), n // WIDE_ROWS)


_X, _Y, _Z, _VX, _VY, _ROLL, _PITCH = S.X, S.Y, S.Z, S.VX, S.VY, S.ROLL, S.PITCH
"""The state's columns :func:`_periods` reads, as module constants (numba reads no
class attributes)."""


def _top_speed(params: PlannerParams) -> float:
    """The governor's top speed, m/s: the saturated attraction's pull against the damping,
    ``k_a d_l / xi`` (eqs (6), (46)); none without a saturation or a damping."""
    if not math.isfinite(params.d_l) or params.damping <= 0:
        return math.inf
    return params.k_a * params.d_l / params.damping


def _restart_cycle(w: _Working, row: int, xy: np.ndarray, goal_distance: float) -> None:
    """Start row ``row``'s limit-cycle window afresh at ``xy``."""
    w.cycle_anchor[row] = xy
    w.cycle_xy_sum[row] = 0.0
    w.cycle_count[row] = 0
    w.cycle_goal_distance[row] = goal_distance


def _restart_window(w: _Working, row: int, xy: np.ndarray) -> None:
    """Start row ``row``'s stall window afresh at ``xy``."""
    w.anchor[row] = xy
    w.xy_sum[row] = 0.0
    w.force_sum[row] = 0.0
    w.count[row] = 0


def simulate(vehicles: Sequence[Vehicle], params: SimParams = SimParams()) -> list[RunResult]:
    """Fly ``vehicles`` together to their ends."""
    return Simulation(vehicles, params).run()


def fly(
    scene: Scene | str | Path,
    planner: str | None = None,
    *,
    overrides: Mapping[str, Mapping[str, Any]] | None = None,
) -> RunResult:
    """Fly one planner on ``scene`` (a :class:`Scene`, a scene file or a shipped scene's
    name) to the end, as ``apf-viz run`` does: ``planner`` (default: the scene's, else
    the default planner) with the scene's parameters, then ``overrides`` by table
    (``{"planner": {"k_r": 950}, "sim": {"t_max": 60}}``)."""
    (result,) = compare(scene, [planner] if planner is not None else None, overrides=overrides).values()
    return result


def compare(
    scene: Scene | str | Path,
    planners: Sequence[str] | None = None,
    *,
    overrides: Mapping[str, Mapping[str, Any]] | None = None,
) -> dict[str, RunResult]:
    """Fly several planners on ``scene`` at once (one batch), as ``apf-viz compare``
    does: ``planners`` (default: every planner of :data:`~apf_viz.planning.PLANNERS`),
    with the scene's parameters, then ``overrides`` by table; a planner override applies
    to the planners that use its key. The results by planner, in the order asked for."""
    if not isinstance(scene, Scene):
        scene = scenes.load(scene)
    overrides = dict(overrides or {})
    names = list(planners) if planners is not None else list(PLANNERS)
    vehicles = []
    for name in names:
        spec = get_planner(name)
        mine = {k: v for k, v in overrides.get("planner", {}).items() if k in spec.uses}
        vehicles.append(make_vehicle(scene, name, {**overrides, "planner": mine}))
    results = simulate(vehicles, sim_params(scene, overrides.get("sim")))
    return {r.vehicle.planner: r for r in results}
