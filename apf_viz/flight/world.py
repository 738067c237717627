"""The world a flight flies, as a value: an edit returns a new :class:`World`.

A world is the scene as loaded and edited (obstacles with stable ids, the start, the
goal), the planner chosen, compare mode, and the gains edited, by planner. Nothing here
changes in place: the app's runner keeps the world it has until an edit gives it a new
one, so a load or an edit that fails leaves the old world as it was. Every edit is
checked by the scene file's own rules (start and goal inside the bounds and clear of
obstacles, parameters in range) and raises ``ValueError`` (a
:class:`~apf_viz.worlds.scene.SceneError` or a :class:`~apf_viz.checks.ParamError`) if they
refuse it.

The app edits a world by its ``with_*`` methods; a scene file's ``[[edits]]``
(:class:`~apf_viz.worlds.scene.Edit`) are made by :meth:`World.applied`, and
:meth:`World.edits_to` gives the edits that turn one world into another, so that a
flight edited in the app is written as a scene ``apf-viz run`` replays. Headless: the
app and the command line share it.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any

from apf_viz.flight.simulation import Vehicle, make_vehicle
from apf_viz.planning import PLANNERS, PlannerParams, choose_planner, get_planner
from apf_viz.worlds import params
from apf_viz.worlds import scene as scenes
from apf_viz.worlds.params import SimParams
from apf_viz.worlds.scene import Edit, Obstacle, Scene

CONTROLLER_KEYS: tuple[str, ...] = ("max_tilt_deg",)
"""The controller parameters the app lets the user change."""

Edits = Mapping[str, Any]
"""Parameters edited in the app: field name -> value (read-only)."""


def _frozen(values: Mapping[str, Any]) -> Edits:
    return MappingProxyType(dict(values))


@dataclass(frozen=True)
class World:
    """The world at one instant of the app; change it with its ``with_*`` methods."""

    scene: Scene
    """The world as loaded and edited, with the scene file's own overrides."""
    obstacle_ids: tuple[int, ...]
    """A stable id for each of ``scene.obstacles`` (ids never repeat, so a stale edit
    cannot hit an obstacle made after it was sent)."""
    next_id: int
    """The id the next obstacle gets."""
    planner: str
    """The chosen planner: the one the sliders and the surface show."""
    compare: bool
    """Every planner flies (else the chosen one alone)."""
    planner_edits: Mapping[str, Edits]
    """Planner parameters edited in the app, by planner."""
    controller_edits: Edits
    """Controller parameters edited in the app (:data:`CONTROLLER_KEYS`)."""
    source: str = ""
    """The scene file's name without suffix, if it came from one."""
    version: int = 0
    """Increases with every change of the field (obstacles, start, goal, planner,
    parameters): the potential surface depends on nothing else."""
    loads: int = 1
    """Increases with every scene loaded (the GUI then shows its parameters)."""
    flown: tuple[str, ...] = ()
    """The planners that fly in compare mode (empty: every planner)."""
    loaded: Scene | None = None
    """The scene as it was loaded (the Scene panel says what was edited since)."""
    loaded_ids: tuple[int, ...] = ()
    """The ids its obstacles had then."""

    @staticmethod
    def open(scene: Scene, planner: str | None = None, *, compare: bool = False, source: str = "",
             after: World | None = None, flown: tuple[str, ...] = ()) -> World:  # fmt: skip
        """The world of ``scene`` as loaded, flown by ``planner`` (default: the scene's,
        else the default planner); in compare mode by ``flown`` (default: every planner).
        ``after`` is the world it replaces: ids, versions and the load count carry on
        from it. The scene's ``[[edits]]`` are not made here (a flight makes them at
        their times: :func:`apf_viz.flight.flightlog.replay`)."""
        spec = choose_planner(planner, scene.planner)
        first = after.next_id if after is not None else 0
        scene = dataclasses.replace(scene, edits=()) if scene.edits else scene
        ids = tuple(range(first, first + len(scene.obstacles)))
        return World(
            scene=scene,
            obstacle_ids=ids,
            next_id=first + len(scene.obstacles),
            planner=spec.name,
            compare=compare,
            planner_edits=MappingProxyType({p: _frozen({}) for p in PLANNERS}),
            controller_edits=_frozen({}),
            source=source,
            version=after.version + 1 if after is not None else 0,
            loads=after.loads + 1 if after is not None else 1,
            flown=tuple(flown),
            loaded=scene,
            loaded_ids=ids,
        )

    # Reading ----------------------------------------------------------------------------

    @property
    def planners(self) -> tuple[str, ...]:
        """The planners that fly: every planner in compare mode, else the chosen one."""
        return (self.flown or tuple(PLANNERS)) if self.compare else (self.planner,)

    @property
    def sim_params(self) -> SimParams:
        """The scene's simulation parameters."""
        return self.scene.params("sim")

    def vehicle(self, planner: str) -> Vehicle:
        """The vehicle ``planner`` flies: the scene's parameters, then the app's edits."""
        edits = {"planner": self.planner_edits[planner], "controller": self.controller_edits}
        return make_vehicle(self.scene, planner, edits)

    def index(self, oid: int) -> int:
        """Where obstacle ``oid`` is in ``scene.obstacles``."""
        try:
            return self.obstacle_ids.index(oid)
        except ValueError:
            raise ValueError(f"no obstacle with id {oid}") from None

    def as_scene(self) -> Scene:
        """The world as a scene file holds it: the chosen planner, with its parameters
        and the controller's as edited in the app.

        A scene has one ``[planner]`` table, so the chosen planner's edits go in for
        every key it uses, and another planner's for a key only that planner uses
        (``eta``, ``zhu_agents``, ``robot_width``...): compare mode reloads as it was
        flown. An edit to a shared key made for another planner alone has no place in the
        file."""
        overrides: dict[str, Mapping[str, Any]] = {k: dict(v) for k, v in self.scene.overrides.items()}
        uses = PLANNERS[self.planner].uses
        planner = dict(overrides.get("planner", {}))
        for name, edits in self.planner_edits.items():
            for key, value in edits.items():
                users = [p for p in PLANNERS if key in PLANNERS[p].uses]
                if (key in uses and name == self.planner) or (key not in uses and users == [name]):
                    planner[key] = value
        if planner:
            overrides["planner"] = planner
        if self.controller_edits:
            overrides["controller"] = {**dict(overrides.get("controller", {})), **self.controller_edits}
        return dataclasses.replace(self.scene, planner=self.planner, overrides=overrides)

    # Edits ------------------------------------------------------------------------------

    def _edited(self, scene: Scene, ids: tuple[int, ...] | None = None, **changes: Any) -> World:
        checked = scenes.parse(scenes.to_dict(scene), "edit")  # the scene file's own rules
        return dataclasses.replace(self, scene=checked, obstacle_ids=self.obstacle_ids if ids is None else ids,
                                   version=self.version + 1, **changes)  # fmt: skip

    def with_obstacle(self, x: float, y: float, radius: float, index: int | None = None) -> World:
        """A new obstacle at ``(x, y)``, m, of ``radius``, m, at ``index`` in the
        obstacles (default: after the others)."""
        obstacles, ids = list(self.scene.obstacles), list(self.obstacle_ids)
        at = len(obstacles) if index is None else index
        if not 0 <= at <= len(obstacles):
            raise ValueError(f"no place {index} among {len(obstacles)} obstacles")
        obstacles.insert(at, Obstacle(float(x), float(y), float(radius)))
        ids.insert(at, self.next_id)
        return self._edited(dataclasses.replace(self.scene, obstacles=tuple(obstacles)), tuple(ids),
                            next_id=self.next_id + 1)  # fmt: skip

    def with_obstacle_moved(self, oid: int, x: float, y: float, radius: float | None = None) -> World:
        """Obstacle ``oid`` moved to ``(x, y)``, m (and given ``radius``, m, if one is given)."""
        i = self.index(oid)
        obstacles = list(self.scene.obstacles)
        r = obstacles[i].radius if radius is None else float(radius)
        obstacles[i] = dataclasses.replace(obstacles[i], x=float(x), y=float(y), radius=r)
        if obstacles[i] == self.scene.obstacles[i]:
            return self
        return self._edited(dataclasses.replace(self.scene, obstacles=tuple(obstacles)))

    def without_obstacle(self, oid: int) -> World:
        i = self.index(oid)
        obstacles = self.scene.obstacles[:i] + self.scene.obstacles[i + 1 :]
        return self._edited(dataclasses.replace(self.scene, obstacles=obstacles),
                            self.obstacle_ids[:i] + self.obstacle_ids[i + 1 :])  # fmt: skip

    def with_goal(self, x: float, y: float) -> World:
        return self._edited(dataclasses.replace(self.scene, goal=(float(x), float(y))))

    def with_start(self, x: float, y: float) -> World:
        return self._edited(dataclasses.replace(self.scene, start=(float(x), float(y))))

    def restored(self, past: World) -> World:
        """This world with the edits of ``past`` (its obstacles, start, goal and
        gains): what an undo goes back to. The planner, compare mode and the scene
        loaded stay. An obstacle ``past`` has and this world has not (a deletion
        undone) comes back as a new obstacle, with a new id: a vehicle senses it afresh,
        as it does an obstacle added (so that the edits written for the flight replay
        it exactly); ids are never given twice."""
        here = set(self.obstacle_ids)
        next_id = max(self.next_id, past.next_id)
        ids = []
        for oid in past.obstacle_ids:
            if oid in here:
                ids.append(oid)
            else:
                ids.append(next_id)
                next_id += 1
        return dataclasses.replace(self, scene=past.scene, obstacle_ids=tuple(ids),
                                   planner_edits=past.planner_edits, controller_edits=past.controller_edits,
                                   next_id=next_id, version=self.version + 1)  # fmt: skip

    def with_planner(self, name: str) -> World:
        get_planner(name)
        return self if name == self.planner else dataclasses.replace(self, planner=name, version=self.version + 1)

    def with_compare(self, on: bool) -> World:
        return self if on == self.compare else dataclasses.replace(self, compare=on, version=self.version + 1)

    def with_param(self, key: str, value: float) -> World:
        """A gain or range of the chosen planner (a :class:`PlannerParams` field; in
        compare mode every flying planner's that uses it) or a controller parameter of
        :data:`CONTROLLER_KEYS`, set to ``value``; ``self`` if nothing changes. Raises
        :class:`~apf_viz.checks.ParamError` (the world unchanged) if any planner would refuse it."""
        if key in CONTROLLER_KEYS:
            checked = params.override(self.vehicle(self.planner).controller, {key: value})
            if self.controller_edits.get(key) == getattr(checked, key):
                return self
            edits = _frozen({**self.controller_edits, key: getattr(checked, key)})
            return dataclasses.replace(self, controller_edits=edits, version=self.version + 1)
        params.kind_of(PlannerParams, key)  # an unknown key: ParamError
        targets = [p for p in self.planners if key in PLANNERS[p].uses] or [self.planner]
        new = {p: getattr(params.override(self.vehicle(p).params, {key: value}), key) for p in targets}
        changed = [p for p in targets if getattr(self.vehicle(p).params, key) != new[p]]
        if not changed:
            return self
        by_planner = {p: dict(e) for p, e in self.planner_edits.items()}
        for p in changed:
            by_planner[p][key] = new[p]
        frozen = MappingProxyType({p: _frozen(e) for p, e in by_planner.items()})
        return dataclasses.replace(self, planner_edits=frozen, version=self.version + 1)

    # Edits as data ----------------------------------------------------------------------

    def applied(self, edit: Edit) -> World:
        """This world with ``edit`` made (an ``[[edits]]`` entry, its obstacle an index
        into the obstacles now); raises ``ValueError`` as the ``with_*`` methods do."""

        def oid() -> int:
            if edit.obstacle is None or not 0 <= edit.obstacle < len(self.obstacle_ids):
                raise ValueError(f"no obstacle {edit.obstacle} (there are {len(self.obstacle_ids)})")
            return self.obstacle_ids[edit.obstacle]

        match edit.what:
            case "add":
                assert edit.position is not None
                r = 0.5 if edit.radius is None else edit.radius
                return self.with_obstacle(*edit.position, r, index=edit.obstacle)
            case "move":
                o = self.scene.obstacles[self.index(oid())]
                x, y = edit.position if edit.position is not None else (o.x, o.y)
                return self.with_obstacle_moved(oid(), x, y, edit.radius)
            case "delete":
                return self.without_obstacle(oid())
            case "goal":
                assert edit.position is not None
                return self.with_goal(*edit.position)
            case "set":
                assert edit.key is not None and edit.value is not None
                return self.with_param(edit.key.removeprefix("controller."), edit.value)
            case "planner":
                assert edit.planner is not None
                return self.with_planner(edit.planner)
        raise ValueError(f"unknown edit {edit.what!r}")

    def edits_to(self, after: World, t: float) -> list[Edit]:
        """The edits, at ``t`` s, that make this world ``after`` when made in turn by
        :meth:`applied`: obstacles deleted, then added (each at its index), then moved,
        the goal, the gains that changed for a planner that flies, and the planner (the
        start and compare mode are not edits: a flight starts again for them)."""
        out: list[Edit] = []
        kept = set(after.obstacle_ids)
        ids = list(self.obstacle_ids)
        for oid in self.obstacle_ids:
            if oid not in kept:
                out.append(Edit(t, "delete", ids.index(oid)))
                ids.remove(oid)
        before = dict(zip(self.obstacle_ids, self.scene.obstacles, strict=True))
        for k, (oid, o) in enumerate(zip(after.obstacle_ids, after.scene.obstacles, strict=True)):
            if oid not in before:
                ids.insert(k, oid)
                out.append(Edit(t, "add", k if k < len(ids) - 1 else None, (o.x, o.y), o.radius))
        if ids != list(after.obstacle_ids):  # not expected: the worlds' obstacles in another order
            raise ValueError("the obstacles of the two worlds are not in one order")
        for k, (oid, o) in enumerate(zip(after.obstacle_ids, after.scene.obstacles, strict=True)):
            if oid in before and before[oid] != o:
                out.append(Edit(t, "move", k, (o.x, o.y), o.radius))
        if after.scene.goal != self.scene.goal:
            out.append(Edit(t, "goal", position=after.scene.goal))
        for key in sorted({k for p in after.planners for k in after.planner_edits[p]}
                          | {k for p in after.planners for k in self.planner_edits[p]}):  # fmt: skip
            users = [p for p in after.planners if key in PLANNERS[p].uses] or [after.planner]
            changed = [p for p in users
                       if getattr(after.vehicle(p).params, key) != getattr(self.vehicle(p).params, key)]  # fmt: skip
            if changed:
                who = after.planner if after.planner in changed else changed[0]
                out.append(Edit(t, "set", key=key, value=getattr(after.vehicle(who).params, key)))
        for key in CONTROLLER_KEYS:
            new = getattr(after.vehicle(after.planner).controller, key)
            if new != getattr(self.vehicle(after.planner).controller, key):
                out.append(Edit(t, "set", key=f"controller.{key}", value=new))
        if after.planner != self.planner and not after.compare:
            out.append(Edit(t, "planner", planner=after.planner))
        return out

    @functools.cached_property
    def changes(self) -> str:
        """What was edited since the scene was loaded, in words: "1 obstacle added, 2
        moved, the goal moved, k_r changed" ("" if nothing); worked out once per world."""
        loaded = self.loaded
        if loaded is None:
            return ""
        before = dict(zip(self.loaded_ids, loaded.obstacles, strict=True))
        now = dict(zip(self.obstacle_ids, self.scene.obstacles, strict=True))
        added = sum(oid not in before for oid in now)
        deleted = sum(oid not in now for oid in before)
        moved = sum(oid in before and before[oid] != o for oid, o in now.items())
        parts = []
        for n, verb in ((added, "added"), (moved, "moved"), (deleted, "deleted")):
            if n:
                parts.append(f"{n} obstacle{'s' if n != 1 else ''} {verb}" if not parts else f"{n} {verb}")
        if self.scene.start != loaded.start:
            parts.append("the start moved")
        if self.scene.goal != loaded.goal:
            parts.append("the goal moved")
        gains = sorted({k for p in self.planners for k in self.planner_edits[p]} | set(self.controller_edits))
        if gains:
            parts.append(f"{', '.join(gains)} changed")
        return ", ".join(parts)
