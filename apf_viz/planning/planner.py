"""What a planner is: its parameters, the one interface every planner implements, and
the table they are registered in.

A :class:`Planner` says how its field is built for a batch (:meth:`Planner.model`: the
arrays of :class:`~apf_viz.planning.model.FieldModel`, which compiled loops evaluate
for every vehicle at once), whether every force it flies goes through the speed
governor (:attr:`Planner.governed`), what per-vehicle state it keeps in a simulation
(:meth:`Planner.crew`: a :class:`Crew`, handed each control period the arrays of all
its vehicles, which may steer them, tell the simulation of traps its own tests find,
and say what it does when the simulation finds one), and what the app draws for it
(:meth:`Planner.map_potential`, :attr:`Planner.arrows`, :attr:`Planner.discs`). The
simulation, the sweep and the app call these and nothing else: a new planner is one
module that defines its :class:`Planner` and calls :func:`register`.

:class:`FieldPlanner` is a planner flown by its field alone (the paper's four); the
planners of :mod:`apf_viz.planning.harmonic` and :mod:`apf_viz.planning.escape` keep a
navigation map per vehicle.
"""

from __future__ import annotations

import enum
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

from apf_viz.checks import ParamError, check_numbers
from apf_viz.planning.model import FieldModel, VirtualDiscs, field_model

if TYPE_CHECKING:
    from apf_viz.planning.solver import MapSolver

MAX_ZHU_AGENTS = 100
"""Most internal agents in one of Zhu et al.'s chains (each agent is a disc of the
field; the paper's figures need 2)."""


@dataclass(frozen=True)
class PlannerParams:
    """Gains and ranges of a planner. Each planner reads the fields it lists in
    :attr:`Planner.uses` and has its own defaults (:data:`PLANNERS`)."""

    k_a: float = 1.0
    """Attraction gain, N/m: K_a of eqs (10)-(12), k_a of eq (5)."""
    d_l: float = 10.0
    """Distance from the goal beyond which the attraction saturates at ``k_a d_l``, m
    (eqs (44)-(47)). ``inf`` never saturates (Khatib)."""
    k_r: float = 900.0
    """Repulsion gain K_r of eq (13), N m^2 (``modified``, ``zhu``, ``virtual``)."""
    eta: float = 17500.0
    """Repulsion gain eta of Khatib's eq (7), N m^3 (``khatib``)."""
    d_o: float = 15.0
    """Range of the repulsion, measured from an obstacle's surface, m: d_o of
    eqs (50)-(53), rho_0 of eq (7)."""
    damping: float = 2.0
    """Velocity damping xi, N s/m: the ``-xi xdot`` of eq (6), in every planner."""
    sensing_range: float = 25.0
    """An obstacle counts once its surface comes this close to the vehicle, m, and
    stays known after (the area is unknown in advance)."""
    robot_width: float = 16.0
    """Gaps between obstacle surfaces narrower than this are closed, m (``virtual``).
    Not the airframe's width (0.96 m) but the narrowest gap the planner flies through:
    16 m closes the gaps of Figs. 7 and 8 (13 and 15 m between surfaces) and not that
    of Fig. 9 (17 m), as in the paper."""
    zhu_agents: int = 2
    """Number of internal agents in Zhu et al.'s chain (``zhu``)."""
    zhu_agent_radius: float = 3.4
    """Largest radius of an internal agent, m (``zhu``): the chain spans gaps up to
    ``2 zhu_agents zhu_agent_radius``."""
    nav_cell: float = 0.5
    """Spacing of the grid the navigation fields are computed on, m (``harmonic``,
    ``escape``)."""
    nav_margin: float = 0.2
    """Room beyond the airframe's half-size by which the obstacles are inflated on that
    grid, m: the governor's ``stop_margin``, so that a route leads only through passages
    the governor lets the vehicle fly; at most the sweep's solvability margin (0.5 m)
    less half a cell, so that a passage the sweep calls solvable (0.96 m + 2 x 0.5 m
    between surfaces) keeps a free band at least a cell wide on the grid."""
    nav_keep_off: float = 1.5
    """Where there is room, the escape's route keeps this far from the inflated
    obstacles, m (nearer costs more) (``escape``)."""
    leave_margin: float = 1.0
    """The escape hands back to the modified field once the vehicle is this much nearer
    the goal than where it was trapped, m (``escape``)."""
    brake: float = 1.0
    """The deceleration the speed governor keeps in hand, m/s^2: the vehicle approaches
    each obstacle it knows no faster than it could stop at ``brake`` short of it
    (:mod:`apf_viz.planning.governor`; ``harmonic``, ``escape``), a fifth of what the tilt limit
    allows, so that the braking asked for is the braking flown."""
    edge_guard: float = 5.0
    """Nearer the world's edge than this, m, heading out, the vehicle is trapped at the
    edge and escapes by its map (``escape``): the modified field's pull past the goal
    carries the vehicle about 5 m at its top speed."""
    patience: float = 12.0
    """On the modified field, no nearer the goal by 1 m for this long, s, the vehicle is
    trapped (an orbit too wide for the limit-cycle test, a swing through a walled
    chamber's minimum) and escapes by its map (``escape``): at 30 s, escape spent half
    its flight in a BARN-like start chamber."""
    stop_margin: float = 0.2
    """The speed governor keeps the vehicle able to stop this far beyond the airframe's
    half-size from every known obstacle, m (:mod:`apf_viz.planning.governor`; ``harmonic``,
    ``escape``), at ``brake``."""

    def __post_init__(self) -> None:
        check_numbers(self, may_be_inf=("d_l",), positive=("d_o", "d_l"))
        if not 0.05 <= self.nav_cell <= 10.0:
            raise ParamError("nav_cell", f"must be in [0.05, 10] m, got {self.nav_cell!r}")
        if self.zhu_agents > MAX_ZHU_AGENTS:
            raise ParamError("zhu_agents", f"must be <= {MAX_ZHU_AGENTS}, got {self.zhu_agents!r}")


MODIFIED_USES: tuple[str, ...] = ("k_a", "d_l", "k_r", "d_o", "damping", "sensing_range")
"""The parameters of the paper's modified field, which the planners built on it read too."""


@dataclass(frozen=True)
class Guidance:
    """What a guided vehicle's navigation field is doing, for the app and the status."""

    force: np.ndarray | None
    """The pull it flies by now, N ``(2,)`` (in place of the attraction and repulsion);
    None while ``escape`` flies the modified field."""
    potential: float
    """Its navigation potential there, J (nan when none)."""
    text: str
    """In words: "escaping by its map since t = 31.2 s, until 12.0 m from the goal;
    trapped at (44.0, 32.1) m by a local minimum"."""
    route: np.ndarray
    """The route its field leads along from where it is, ``(K, 2)``, m (empty: none)."""
    trapped_at: tuple[float, float] | None
    """Where it was trapped last, m (``escape``)."""


class State:
    """What a planner keeps of a vehicle across the segments of a flight edited mid-way
    (each segment is a simulation of its own whose clock starts at 0 s)."""

    def shifted(self, dt: float) -> State:
        """This state with its times ``dt`` s later: on another clock."""
        raise NotImplementedError


class Reaction(enum.Enum):
    """What a vehicle does when the simulation finds it trapped (a true local minimum or a
    limit cycle) or its planner's own tests do (:meth:`Crew.check`)."""

    ENDS = "ends"
    """The run ends there, ``local_minimum`` (the paper's planners)."""
    ESCAPES = "escapes"
    """It begins an escape of its own (an ``escape`` event; the simulation's trap
    windows start afresh)."""
    FLIES_ON = "flies_on"
    """No trap for it (slowed on its map, say): it flies on, its stall window afresh."""
    NO_PATH = "no_path"
    """It would escape, but its map has no path to the goal: the outcome ``no_path``."""


@dataclass
class Steered:
    """What a :class:`Crew` asks of its vehicles for one control period (rows as given to
    :meth:`Crew.steer`)."""

    flies: np.ndarray
    """Which rows fly the force below in place of their field's attraction and
    repulsion (the simulation's damping stays), ``(K,)`` bool."""
    force: np.ndarray
    """That force, N, ``(K, 2)``."""
    potential: np.ndarray
    """Its potential there, J, ``(K,)`` (recorded in place of the field's)."""
    lost: list[int] = field(default_factory=list)
    """Vehicles whose map, solved anew, joins them to the goal by no free path: their
    outcome is ``no_path``."""


ASCENT_LOG, DESCENT_DISTANCE = 0, 1
"""The laws of a map's pull the compiled loop knows (:attr:`Compiled.law`): climb a
field ``psi`` in [0, 1] whose potential is ``-k_a d_l ln psi`` (a harmonic map), or
descend a distance whose potential is the modified attraction's law of it (a geodesic
map)."""


@dataclass
class Compiled:
    """What a :class:`Crew` hands the simulation's compiled loop so that it flies its
    vehicles' control periods without calling it (rows as the ``vids`` asked for): the
    maps as flat arrays and the modes as numbers, no objects. The loop gives the batch
    back to Python (and so to :meth:`Crew.check` and :meth:`Crew.steer`) for any period
    in which one of these rows would change its mode: a row that flies by its map and
    senses a new obstacle (its map is solved again), one that would leave its map for
    its field, one whose watch finds the world's edge ahead or no progress."""

    steering: np.ndarray
    """Which rows fly by their map's pull, ``(K,)`` bool (the others fly their field)."""
    law: np.ndarray
    """Each row's map law, :data:`ASCENT_LOG` or :data:`DESCENT_DISTANCE`, ``(K,)`` int."""
    leave_at: np.ndarray
    """A row that flies by its map leaves it for its field nearer the goal than this, m,
    and out of the repulsion range ``d_o`` of every known obstacle (-inf: never), ``(K,)``."""
    watches: np.ndarray
    """Which rows, on their field, watch for the world's edge ahead (within
    ``edge_guard``, m, heading out) and for progress (1 m nearer the goal within
    ``patience``, s), ``(K,)`` bool."""
    edge_guard: np.ndarray
    patience: np.ndarray
    best_distance: np.ndarray
    """The nearest to the goal each row has come since ``best_time``, m; the loop
    updates it and the crew reads it back (:meth:`Crew.flown`), ``(K,)``."""
    best_time: np.ndarray
    """When that was, s, ``(K,)``."""
    maps: list[np.ndarray]
    """The maps the rows fly by, each a field of ``(rows, columns)`` nodes, float (a map
    that several rows fly by is here once); the simulation packs every crew's maps
    into one flat array for the loop."""
    map_of: np.ndarray
    """Each row's map, an index into :attr:`maps` (-1: none), ``(K,)`` int; its node
    ``(0, 0)`` at ``origin[k]``, m, its nodes ``cell[k]`` m apart."""
    origin: np.ndarray
    cell: np.ndarray
    pulled: np.ndarray
    """The last pull each row flew by its map, N, ``(K, 2)`` (the loop writes it)."""
    pulled_potential: np.ndarray
    """Its potential, J, ``(K,)`` (the loop writes it)."""

    ROWS: ClassVar[tuple[str, ...]] = ("steering", "law", "leave_at", "watches", "edge_guard", "patience",
                                       "best_distance", "best_time", "map_of", "origin", "cell", "pulled",
                                       "pulled_potential")  # fmt: skip
    """The per-row arrays (all but :attr:`maps`)."""
    WRITTEN: ClassVar[tuple[str, ...]] = ("best_distance", "best_time", "pulled", "pulled_potential")
    """Those the compiled loop writes."""

    @staticmethod
    def empty(k: int) -> Compiled:
        """``k`` rows that fly their field and watch nothing, no map (the last pull unknown: NaN)."""
        return Compiled(np.zeros(k, dtype=np.bool_), np.zeros(k, dtype=np.int64), np.full(k, -np.inf),
                        np.zeros(k, dtype=np.bool_), np.zeros(k), np.zeros(k), np.zeros(k), np.zeros(k), [],
                        np.full(k, -1, dtype=np.int64), np.zeros((k, 2)), np.ones(k), np.full((k, 2), np.nan),
                        np.full(k, np.nan))  # fmt: skip


class Crew:
    """The per-vehicle state of one planner's vehicles in one simulation, handled as a
    batch: each method takes the vehicles' ids (``vids``) and arrays with a row each.
    The base class keeps none: its vehicles fly their field and a trap ends their run."""

    def compiled(self, vids: Sequence[int]) -> Compiled | None:
        """The arrays with which the compiled loop flies these vehicles' periods
        (:class:`Compiled`); None: not now, every period goes through :meth:`check` and
        :meth:`steer` (the base class: always)."""
        return None

    def flown(self, vids: Sequence[int], compiled: Compiled) -> None:
        """The compiled loop flew periods with ``compiled`` (from :meth:`compiled`): its
        figures read back into the crew's state."""

    def check(self, vids: Sequence[int], xy: np.ndarray, velocity: np.ndarray, t: float) -> list[tuple[int, str]]:
        """Traps its own tests find now (its vehicles at ``xy``, m, moving at
        ``velocity``, m/s, at ``t``, s): ``(vid, why)`` pairs, which the simulation
        handles as it does a trap it finds (:meth:`trapped`)."""
        return []

    def steer(self, vids: Sequence[int], xy: np.ndarray, velocity: np.ndarray, known: Sequence[np.ndarray],
              t: float) -> Steered | None:  # fmt: skip
        """Its vehicles' forces for this control period (``known``: what each has sensed,
        over its own obstacles); None: they fly their field."""
        return None

    def trapped(self, vid: int, where: np.ndarray, known: np.ndarray, t: float, why: str) -> Reaction:
        """Vehicle ``vid`` is trapped at ``where``, m, by ``why`` (``local_minimum``,
        ``limit_cycle``, or a reason of :meth:`check`): what it does."""
        return Reaction.ENDS

    def guidance(self, vid: int, xy: np.ndarray) -> Guidance | None:
        """What its navigation is doing, for the app and the status (None: nothing)."""
        return None

    def mode(self, vid: int) -> State | None:
        """Its state, to resume it in a later simulation of the same flight (None: none)."""
        return None

    def set_clock(self, offset: float) -> None:
        """This simulation began ``offset`` s into its flight (a flight edited mid-way is
        flown in segments): the times a guide gives in words are the flight's."""


@dataclass(frozen=True)
class Member:
    """One vehicle of a :class:`Crew`: what its planner needs to keep its state."""

    vid: int
    bounds: tuple[float, float, float, float]
    """Its world's box: xmin, xmax, ymin, ymax in m."""
    obstacles: np.ndarray
    """Its scene's obstacles, ``(M, 3)``: x, y, radius in m."""
    goal: tuple[float, float]
    params: PlannerParams
    body_radius: float
    """The airframe's half-size, m."""
    mode: State | None = None
    """The state to resume (a later segment of a flight edited mid-way), on this
    simulation's clock; None: afresh."""


@dataclass(frozen=True)
class Planner:
    """A named planner (see the module): the base of every planner."""

    name: str
    title: str
    color: tuple[int, int, int]
    """RGB 0-255 of this planner's paths and vehicle, in figures and in the app: at
    least 40 (CIE76) from every force arrow's colour (:mod:`apf_viz.output.colours`)."""
    uses: tuple[str, ...]
    """The :class:`PlannerParams` fields this planner reads."""
    defaults: PlannerParams
    governed: bool = False
    """Is every force it flies held to what lets it stop before the obstacles it knows
    (:mod:`apf_viz.planning.governor`)? The planners that claim never to collide are;
    the paper's fly their fields as published."""
    discs: str = ""
    """What its field's discs beside the obstacles are called in the app's key
    (``"virtual discs"``, ``"Zhu's agents"``; ``""``: it makes none)."""

    def model(self, params: PlannerParams, obstacles: np.ndarray, goal: Sequence[float], *,
              discs: bool = True) -> FieldModel:  # fmt: skip
        """The field model (N = 1) of this planner with ``params`` for ``obstacles``
        ``(M, 3)`` (x, y, radius in m) and ``goal`` (x, y in m); without the discs it
        adds beside the obstacles if not ``discs``. Raises
        :class:`~apf_viz.checks.ParamError` if it cannot be built (its discs beyond the
        limit a field may hold)."""
        raise NotImplementedError

    def crew(self, members: Sequence[Member], solver: MapSolver | None) -> tuple[Crew | None, dict[int, str]]:
        """Its per-vehicle state for ``members`` in one simulation (``solver``: solves
        navigation maps off the simulation's thread, for a world edited mid-flight), or
        None if it keeps none; and, by vehicle, the one-line reason (:func:`refusal`) of
        each member it cannot fly (a navigation grid beyond its limit)."""
        return None, {}

    @property
    def steers(self) -> bool:
        """Does it keep a per-vehicle state that steers its vehicles (:meth:`crew`), whose
        route the app draws?"""
        return False

    @property
    def arrows(self) -> bool:
        """Does its field model give the force it flies (so the app draws its field's
        arrows)? A planner that steers by a map of its own (``harmonic``) does not."""
        return True

    def map_potential(self, bounds: tuple[float, float, float, float], obstacles: np.ndarray,
                      goal: Sequence[float], params: PlannerParams, body_radius: float, x: np.ndarray,
                      y: np.ndarray) -> np.ndarray | None:  # fmt: skip
        """The potential the app's map shows at the points ``x``, ``y`` (m, any equal
        shapes), J, for ``obstacles`` (those known); None: its field model's."""
        return None

    def map_solves(self, bounds: tuple[float, float, float, float], obstacles: np.ndarray, goal: Sequence[float],
                   params: PlannerParams, body_radius: float) -> list[tuple[Any, Any]]:  # fmt: skip
        """What :meth:`map_potential` solves for these arguments, solved in this process
        (where its flights solve the same, shared: :data:`apf_viz.planning.guides.SOLVES`)
        as ``(key, map)`` entries the map worker keeps before it draws, so that it does
        not solve them again; ``[]``: nothing (the worker solves what it needs)."""
        return []


@dataclass(frozen=True)
class FieldPlanner(Planner):
    """A planner flown by its field: the attraction of eqs (10)-(12), (44)-(47) (or
    Khatib's eq (5) with ``d_l = inf``), a repulsion law of
    :func:`apf_viz.planning.fields.repulsion`, and discs of its own beside the
    obstacles."""

    khatib_repulsion: bool = False
    """Eq (7) (``U = 1/2 eta (1/rho - 1/rho_0)^2``) if true, eq (13) (``K_r / rho``) if not."""
    virtual: Callable[[np.ndarray, PlannerParams], VirtualDiscs] | None = None
    """What makes its discs beside the obstacles (the paper's virtual discs, Zhu's agents)."""
    repels: bool = True
    """Do the obstacles repel?"""

    def model(self, params: PlannerParams, obstacles: np.ndarray, goal: Sequence[float], *,
              discs: bool = True) -> FieldModel:  # fmt: skip
        obstacles = np.asarray(obstacles, dtype=float).reshape(-1, 3)
        made = self.virtual(obstacles, params) if (discs and self.virtual is not None) else None
        if not self.repels:
            quadratic, linear = 0.0, 0.0
        elif self.khatib_repulsion:
            quadratic, linear = params.eta, 0.0
        else:
            quadratic, linear = 0.0, params.k_r
        return field_model(goal, params.k_a, params.d_l, quadratic, linear, params.d_o, params.damping,
                           params.sensing_range, obstacles, made)  # fmt: skip


PLANNERS: dict[str, Planner] = {}
"""Every planner by name, in the order registered: the paper's four in the order it
introduces them, then the two that go beyond it (:mod:`apf_viz.planning` registers
them)."""


def register(planner: Planner) -> Any:
    """Add ``planner`` to :data:`PLANNERS` (a name already taken is an error); returns it."""
    if planner.name in PLANNERS:
        raise ValueError(f"a planner called {planner.name!r} is registered already")
    PLANNERS[planner.name] = planner
    return planner


def adopt(planner: Planner | str) -> str:
    """The name of ``planner``, registered first if it is a planner this process has not
    registered (one that travelled to a worker process with the work it is for: a planner
    registered in a user's script is not registered in the app's spawned map worker)."""
    if isinstance(planner, str):
        return planner
    if planner.name not in PLANNERS:
        register(planner)
    return planner.name


PAPER_PLANNERS: tuple[str, ...] = ("khatib", "modified", "zhu", "virtual")
"""The planners of the paper (its table holds their outcomes)."""

DEFAULT_PLANNER = "virtual"
"""The planner flown where neither the user nor the scene names one: the paper's method."""

BASE_PLANNER = "modified"
"""The paper's modified field alone, which ``zhu``, ``virtual`` and ``escape`` build on:
what the benchmarks measure the others against."""

ESCAPE_EVENT = "escape"
"""The event a vehicle's record gets when its planner begins an escape of its own
(:attr:`Reaction.ESCAPES`)."""


class UnknownPlanner(ValueError):
    """A planner name that is not one of :data:`PLANNERS`."""

    def __init__(self, name: object):
        self.name = name
        super().__init__(f"unknown planner {str(name)[:40]!r} (choose from {', '.join(PLANNERS)})")

    def __reduce__(self):  # pickled as its own arguments (a worker's error reaches the parent as itself)
        return (type(self), (self.name,))


def get_planner(name: str) -> Planner:
    """The planner called ``name``; :class:`UnknownPlanner` if there is none."""
    try:
        return PLANNERS[name]
    except (KeyError, TypeError):
        raise UnknownPlanner(name) from None


def choose_planner(requested: str | None, scene_planner: str | None = None) -> Planner:
    """The planner to fly: the one ``requested`` (by the user), else the scene's own
    (``[planner] name``), else :data:`DEFAULT_PLANNER`. An empty name is not a request
    for the default: it is unknown."""
    if requested is not None:
        return get_planner(requested)
    return get_planner(scene_planner if scene_planner is not None else DEFAULT_PLANNER)


def build_model(planner: Planner, params: PlannerParams, obstacles: np.ndarray, goal: Sequence[float]) -> FieldModel:
    """:meth:`Planner.model` of ``planner``: its field model (N = 1) for ``obstacles``
    ``(M, 3)`` and ``goal``. Raises :class:`~apf_viz.checks.ParamError` if it cannot be built."""
    return planner.model(params, obstacles, goal)


def build_or_refuse(
    planner: Planner, params: PlannerParams, obstacles: np.ndarray, goal: Sequence[float]
) -> tuple[FieldModel, str]:
    """:func:`build_model`, or, where ``planner`` cannot be built for these obstacles
    (its discs would exceed the limit a field may hold), the model of its law over the
    real obstacles alone and the one-line reason it is refused
    (``"planner.robot_width: 16 m closes more than ..."``; ``""`` when it is built).
    A refused planner's vehicle does not fly (the outcome ``refused``); the model keeps
    its place in a batch and gives the app a field to draw."""
    try:
        return planner.model(params, obstacles, goal), ""
    except ParamError as e:
        return planner.model(params, obstacles, goal, discs=False), refusal(e)


def refusal(error: ParamError) -> str:
    """The one-line reason a planner is refused for ``error`` (every parameter a planner
    is built from is a planner parameter): ``"planner.KEY: PROBLEM"``."""
    return f"planner.{error.key}: {error.problem}"
