"""The world the app flies, as a value: an edit returns a new :class:`World`.

A world is the scene as loaded and edited (obstacles with stable ids, the start, the
goal), the planner chosen, compare mode, and the gains edited in the app, by planner.
Nothing here changes in place: the runner keeps the world it has until an edit gives
it a new one, so a load or an edit that fails leaves the old world as it was. Every
edit is checked by the scene file's own rules (start and goal inside the bounds and
clear of obstacles, parameters in range) and raises ``ValueError`` (a
:class:`~apf_viz.scene.SceneError` or a :class:`~apf_viz.checks.ParamError`) if they
refuse it.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any

from apf_viz import params
from apf_viz import scene as scenes
from apf_viz.params import SimParams
from apf_viz.planners import PLANNERS, PlannerParams, choose_planner, get_planner
from apf_viz.scene import Obstacle, Scene
from apf_viz.simulation import Vehicle, make_vehicle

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

    @staticmethod
    def open(scene: Scene, planner: str | None = None, *, compare: bool = False, source: str = "",
             after: World | None = None) -> World:  # fmt: skip
        """The world of ``scene`` as loaded, flown by ``planner`` (default: the scene's,
        else the default planner). ``after`` is the world it replaces: ids, versions and
        the load count carry on from it."""
        spec = choose_planner(planner, scene.planner)
        first = after.next_id if after is not None else 0
        return World(
            scene=scene,
            obstacle_ids=tuple(range(first, first + len(scene.obstacles))),
            next_id=first + len(scene.obstacles),
            planner=spec.name,
            compare=compare,
            planner_edits=MappingProxyType({p: _frozen({}) for p in PLANNERS}),
            controller_edits=_frozen({}),
            source=source,
            version=after.version + 1 if after is not None else 0,
            loads=after.loads + 1 if after is not None else 1,
        )

    # Reading ----------------------------------------------------------------------------

    @property
    def planners(self) -> tuple[str, ...]:
        """The planners that fly: every planner in compare mode, else the chosen one."""
        return tuple(PLANNERS) if self.compare else (self.planner,)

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

    def with_obstacle(self, x: float, y: float, radius: float) -> World:
        """A new obstacle at ``(x, y)``, m, of ``radius``, m."""
        obstacles = (*self.scene.obstacles, Obstacle(float(x), float(y), float(radius)))
        return self._edited(dataclasses.replace(self.scene, obstacles=obstacles), (*self.obstacle_ids, self.next_id),
                            next_id=self.next_id + 1)  # fmt: skip

    def with_obstacle_moved(self, oid: int, x: float, y: float) -> World:
        i = self.index(oid)
        obstacles = list(self.scene.obstacles)
        obstacles[i] = dataclasses.replace(obstacles[i], x=float(x), y=float(y))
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
        loaded stay; ids carry on, so an id is never given twice."""
        return dataclasses.replace(self, scene=past.scene, obstacle_ids=past.obstacle_ids,
                                   planner_edits=past.planner_edits, controller_edits=past.controller_edits,
                                   next_id=max(self.next_id, past.next_id), version=self.version + 1)  # fmt: skip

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
