"""The field of a batch of vehicles as arrays, and the compiled loops that evaluate it.

A planner (:mod:`apf_viz.planning.planner`) turns a scene's obstacles, its goal and its
gains into a :class:`FieldModel`: arrays over vehicles that :func:`evaluate` reads to
give the potential and the force, broken down by source, at any array of points, and
:func:`field_sums` evaluates for a whole batch in one compiled loop. Vehicles flying
different planners stack into one model (obstacle lists padded), so a batch of them is
evaluated in one call. The laws are those of :mod:`apf_viz.planning.fields` (the
paper's eqs (5)-(17), (44)-(53)).
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Sequence
from dataclasses import dataclass

import numba
import numpy as np

from apf_viz.planning import fields


@dataclass(frozen=True)
class VirtualDiscs:
    """Virtual obstacles of one vehicle: discs that count once both of their parent
    obstacles are known."""

    centres: np.ndarray
    """Centres, m, shape ``(V, 2)``."""
    radii: np.ndarray
    """Radii, m, shape ``(V,)``."""
    parents: np.ndarray
    """Indices of the two real obstacles that make each disc, shape ``(V, 2)``."""

    @staticmethod
    def empty() -> VirtualDiscs:
        return VirtualDiscs(np.zeros((0, 2)), np.zeros(0), np.zeros((0, 2), dtype=np.intp))


@dataclass(frozen=True)
class FieldModel:
    """The field of N vehicles as arrays over vehicles (leading axis N).

    Obstacle and virtual-obstacle lists are padded to a common length; ``*_valid``
    marks the real entries."""

    goal: np.ndarray
    """Goal positions, m, ``(N, 2)``."""
    k_a: np.ndarray
    """Attraction gains, N/m, ``(N,)``."""
    d_l: np.ndarray
    """Saturation distances, m, ``(N,)``."""
    rep_quadratic: np.ndarray
    """``a`` of :func:`apf_viz.planning.fields.repulsion`, N m^3, ``(N,)``."""
    rep_linear: np.ndarray
    """``b`` of :func:`apf_viz.planning.fields.repulsion`, N m^2, ``(N,)``."""
    d_o: np.ndarray
    """Repulsion ranges, m, ``(N,)``."""
    damping: np.ndarray
    """Damping xi, N s/m, ``(N,)``."""
    sensing_range: np.ndarray
    """Sensing ranges, m, ``(N,)``."""
    obstacle_centres: np.ndarray
    """Real obstacles, m, ``(N, M, 2)``."""
    obstacle_radii: np.ndarray
    """Their radii, m, ``(N, M)``."""
    obstacle_valid: np.ndarray
    """``(N, M)`` bool."""
    virtual_centres: np.ndarray
    """Virtual obstacles, m, ``(N, V, 2)``."""
    virtual_radii: np.ndarray
    """Their radii, m, ``(N, V)``."""
    virtual_parents: np.ndarray
    """The two real obstacles that make each, ``(N, V, 2)`` indices into M."""
    virtual_valid: np.ndarray
    """``(N, V)`` bool."""

    def take(self, index: Sequence[int] | np.ndarray) -> FieldModel:
        """The model of the vehicles at ``index``."""
        index = np.asarray(index, dtype=np.intp)
        return FieldModel(**{f.name: getattr(self, f.name)[index] for f in dataclasses.fields(self)})

    def virtual_active(self, known: np.ndarray) -> np.ndarray:
        """Which virtual obstacles count, ``(N, V)`` bool, given which real obstacles
        are ``known`` ``(N, M)``: those whose two parents are both known."""
        if self.virtual_parents.shape[1] == 0:
            return self.virtual_valid
        rows, parents = np.arange(len(known))[:, None], self.virtual_parents
        return self.virtual_valid & known[rows, parents[..., 0]] & known[rows, parents[..., 1]]

    def active(self, known: np.ndarray | None = None) -> np.ndarray:
        """Which discs of :attr:`disc_centres` count, ``(N, M + V)`` bool, given which
        real obstacles are ``known`` ``(N, M)`` (``None``: all of them)."""
        known = self.obstacle_valid if known is None else known & self.obstacle_valid
        return np.concatenate([known, self.virtual_active(known)], axis=1)

    @functools.cached_property
    def disc_centres(self) -> np.ndarray:
        """Every disc that repels, real obstacles then virtual ones, m, ``(N, M + V, 2)``."""
        return np.concatenate([self.obstacle_centres, self.virtual_centres], axis=1)

    @functools.cached_property
    def disc_radii(self) -> np.ndarray:
        """Their radii, m, ``(N, M + V)``."""
        return np.concatenate([self.obstacle_radii, self.virtual_radii], axis=1)


def field_model(goal: Sequence[float], k_a: float, d_l: float, quadratic: float, linear: float, d_o: float,
                damping: float, sensing_range: float, obstacles: np.ndarray,
                discs: VirtualDiscs | None = None) -> FieldModel:  # fmt: skip
    """The field model (N = 1) of one vehicle: the attraction of ``k_a`` (N/m) saturated
    at ``d_l`` (m), the repulsion law ``U = 1/2 a u^2 + b u`` of :func:`apf_viz.planning.fields.repulsion`
    with ``quadratic`` = ``a`` and ``linear`` = ``b`` over ``obstacles`` ``(M, 3)`` (x,
    y, radius in m) and ``discs`` (virtual ones, counted once their parents are known),
    within ``d_o`` (m), the damping (N s/m) and the sensing range (m)."""
    obstacles = np.asarray(obstacles, dtype=float).reshape(-1, 3)
    discs = discs if discs is not None else VirtualDiscs.empty()

    def one(x: float) -> np.ndarray:
        return np.array([float(x)])

    m, v = len(obstacles), len(discs.radii)
    return FieldModel(
        goal=np.asarray(goal, dtype=float).reshape(1, 2),
        k_a=one(k_a),
        d_l=one(d_l),
        rep_quadratic=one(quadratic),
        rep_linear=one(linear),
        d_o=one(d_o),
        damping=one(damping),
        sensing_range=one(sensing_range),
        obstacle_centres=obstacles[None, :, :2].copy(),
        obstacle_radii=obstacles[None, :, 2].copy(),
        obstacle_valid=np.ones((1, m), dtype=bool),
        virtual_centres=discs.centres.reshape(1, v, 2),
        virtual_radii=discs.radii.reshape(1, v),
        virtual_parents=discs.parents.reshape(1, v, 2).astype(np.intp),
        virtual_valid=np.ones((1, v), dtype=bool),
    )


def _pad(arrays: list[np.ndarray], length: int, fill: float | bool | int) -> np.ndarray:
    out = []
    for a in arrays:
        pad = [(0, 0)] * a.ndim
        pad[1] = (0, length - a.shape[1])
        out.append(np.pad(a, pad, constant_values=fill))
    return np.concatenate(out, axis=0)


def stack_models(models: Sequence[FieldModel]) -> FieldModel:
    """One model of all vehicles of ``models``, obstacle lists padded to a common
    length (padding is far away, zero-sized and invalid)."""
    m = max(x.obstacle_radii.shape[1] for x in models)
    v = max(x.virtual_radii.shape[1] for x in models)
    out = {}
    for f in dataclasses.fields(FieldModel):
        arrays = [getattr(x, f.name) for x in models]
        if f.name.startswith("obstacle_"):
            out[f.name] = _pad(arrays, m, False if f.name.endswith("valid") else 0)
        elif f.name.startswith("virtual_"):
            out[f.name] = _pad(arrays, v, False if f.name.endswith("valid") else 0)
        else:
            out[f.name] = np.concatenate(arrays, axis=0)
    # Padding obstacles sit at the origin with radius 0 but are invalid: never active.
    return FieldModel(**out)


@dataclass(frozen=True)
class FieldEval:
    """Potential and force at a set of points, broken down by source."""

    potential: np.ndarray
    """Total potential, J, shape ``S`` (the points' shape without the last axis)."""
    attraction: np.ndarray
    """Attraction, N, ``S + (2,)``."""
    repulsion: np.ndarray
    """Each real obstacle's repulsion, N, ``S + (M, 2)``."""
    virtual: np.ndarray
    """Each virtual obstacle's repulsion, N, ``S + (V, 2)``."""
    damping: np.ndarray
    """Damping ``-xi v``, N, ``S + (2,)`` (zero where no velocity was given)."""

    @functools.cached_property
    def repulsion_sum(self) -> np.ndarray:
        """The real obstacles' repulsion summed, N, ``S + (2,)``."""
        return self.repulsion.sum(axis=-2)

    @functools.cached_property
    def virtual_sum(self) -> np.ndarray:
        """The virtual obstacles' repulsion summed, N, ``S + (2,)``."""
        return self.virtual.sum(axis=-2)

    @property
    def field(self) -> np.ndarray:
        """Force of the potential alone (attraction and every repulsion), N, eq (9)."""
        return self.attraction + self.repulsion_sum + self.virtual_sum

    @property
    def total(self) -> np.ndarray:
        """Resultant force, N: the field and the damping, eqs (6), (9), (16)-(17)."""
        return self.field + self.damping


def evaluate(
    model: FieldModel,
    points: np.ndarray,
    known: np.ndarray | None = None,
    velocity: np.ndarray | None = None,
    *,
    active: np.ndarray | None = None,
    offset: tuple[np.ndarray, np.ndarray] | None = None,
) -> FieldEval:
    """Potential and force of ``model`` at ``points``.

    Args:
        model: N vehicles' fields.
        points: positions, m: ``(N, 2)``, one per vehicle; or, for a model of one
            vehicle, any ``(..., 2)`` (a grid for the potential surface, say).
        known: which real obstacles each vehicle has sensed, ``(N, M)`` bool; ``None``
            counts every obstacle (the whole map, as for a surface of the full field).
        velocity: vehicles' velocities, m/s, shaped like ``points``, for the damping.
        active: :meth:`FieldModel.active` of ``known``, in its place, for a caller that
            keeps it (it changes only when a vehicle senses something new).
        offset: :func:`apf_viz.planning.fields.offsets` of ``points`` and
            :attr:`FieldModel.disc_centres`, for a caller that has them already.
    """
    points = np.asarray(points, dtype=float)
    if active is None:
        active = model.active(known)
    att_u, att_f = fields.attraction(points, model.goal, model.k_a, model.d_l)
    rep_u, rep_f = fields.repulsion(
        points,
        model.disc_centres,
        model.disc_radii,
        active,
        model.rep_quadratic,
        model.rep_linear,
        model.d_o,
        offset=offset,
    )
    m = model.obstacle_radii.shape[1]
    if velocity is None:
        damping = np.zeros_like(att_f)
    else:
        damping = -model.damping[..., None] * np.asarray(velocity, dtype=float)
    potential = att_u + rep_u[..., :m].sum(axis=-1) + rep_u[..., m:].sum(axis=-1)
    return FieldEval(potential, att_f, rep_f[..., :m, :], rep_f[..., m:, :], damping)


def potential_grid(model: FieldModel, xs: np.ndarray, ys: np.ndarray, known: np.ndarray | None = None) -> np.ndarray:
    """Potential of one vehicle's field on a grid, J, shape ``(ny, nx)``: entry
    ``[i, j]`` is the potential at ``(xs[j], ys[i])``, the
    ``evaluate(model, points, known).potential`` of the grid's points, but computed so
    that each disc's repulsion touches only the grid cells within its range.

    A disc of radius ``r`` repels only where ``rho = |p - c| - r <= d_o``, so only
    inside the square of half-side ``r + d_o`` round its centre: its repulsion is
    evaluated on the rows and columns of that window (a cell of margin either side) and
    added there, disc by disc and point by point in a compiled loop (numba). A 256 x 256
    grid over 100 m x 100 m with 50 obstacles of ``d_o`` 15 m evaluates some 0.3 million
    disc-point distances instead of 3.3 million. The attraction, which has no range, is
    evaluated on every cell. Discs that do not count (unknown obstacles, virtual ones
    whose parents are unknown, padding) are skipped. The laws are those of
    :mod:`apf_viz.planning.fields`; only the order in which the discs' potentials are summed
    differs from :func:`evaluate` (rounding, about 1e-16 of the potential; none with
    fewer than 8 real and 8 virtual discs).

    Args:
        model: one vehicle's field (N = 1): :func:`build_model`, or
            ``simulation.model.take([i])``.
        xs: x of the grid's columns, m, ``(nx,)``, increasing.
        ys: y of the grid's rows, m, ``(ny,)``, increasing.
        known: which real obstacles count, ``(1, M)`` or ``(M,)`` bool; ``None`` counts
            them all (the whole map).
    """
    if model.goal.shape[0] != 1:
        raise ValueError(f"potential_grid takes a model of one vehicle, got {model.goal.shape[0]}")
    xs = np.asarray(xs, dtype=float).reshape(-1)
    ys = np.asarray(ys, dtype=float).reshape(-1)
    if np.any(np.diff(xs) <= 0) or np.any(np.diff(ys) <= 0):
        raise ValueError("xs and ys must be increasing")
    if known is not None:
        known = np.asarray(known, dtype=bool).reshape(1, -1)
    ex, ey = xs - model.goal[0, 0], ys - model.goal[0, 1]
    d = np.sqrt((ex * ex)[None, :] + (ey * ey)[:, None])
    attraction = fields.attraction_potential(d, model.k_a[0], model.d_l[0])
    active = model.active(known)[0]
    a, b, d_o = float(model.rep_quadratic[0]), float(model.rep_linear[0]), float(model.d_o[0])
    m = model.obstacle_radii.shape[1]
    real, virtual = np.zeros_like(attraction), np.zeros_like(attraction)
    ks = np.flatnonzero(active)
    (cx, cy), r = model.disc_centres[0][ks].T, model.disc_radii[0][ks]
    reach = r + d_o  # each disc's window: the cells within its range, a cell of margin either side
    j0 = np.maximum(np.searchsorted(xs, cx - reach) - 1, 0)
    j1 = np.minimum(np.searchsorted(xs, cx + reach, side="right") + 1, len(xs))
    i0 = np.maximum(np.searchsorted(ys, cy - reach) - 1, 0)
    i1 = np.minimum(np.searchsorted(ys, cy + reach, side="right") + 1, len(ys))
    windows = np.column_stack([i0, i1, j0, j1]).astype(np.int64)
    _add_repulsion(xs, ys, np.ascontiguousarray(cx), np.ascontiguousarray(cy), np.ascontiguousarray(r), windows,
                   ks < m, a, b, d_o, real, virtual)  # fmt: skip
    return attraction + real + virtual


@numba.njit(cache=True, nogil=True)
def _repulsion_at(dist: float, radius: float, a: float, b: float, d_o: float) -> float:
    """The repulsion potential, J, at ``dist``, m, from a disc's centre: the law of
    :func:`apf_viz.planning.fields.repulsion_potential` (eqs 12 and 19-20 by the model's
    coefficients ``a``, ``b``), for one point, in the same operations (the tests hold the
    two to the bit)."""
    rho = dist - radius
    if not rho <= d_o:
        return 0.0
    u = 1.0 / max(rho, fields.RHO_MIN) - 1.0 / d_o
    return (0.5 * a * u + b) * u


@numba.njit(cache=True, nogil=True)
def _add_repulsion(xs, ys, cx, cy, radii, windows, is_real, a, b, d_o, real, virtual):
    """Add each disc's repulsion potential, J, to ``real`` or ``virtual`` ``(ny, nx)`` on
    its window ``(i0, i1, j0, j1)`` of rows and columns, disc after disc (the order of
    :func:`potential_grid`'s sum): the loop that would otherwise run in Python, one numpy
    call per disc."""
    for n in range(len(cx)):
        i0, i1, j0, j1 = windows[n, 0], windows[n, 1], windows[n, 2], windows[n, 3]
        out = real if is_real[n] else virtual
        for i in range(i0, i1):
            dy = ys[i] - cy[n]
            for j in range(j0, j1):
                dx = xs[j] - cx[n]
                out[i, j] += _repulsion_at(np.sqrt(dx * dx + dy * dy), radii[n], a, b, d_o)


def potentials(model: FieldModel, points: np.ndarray, known: np.ndarray | None = None) -> np.ndarray:
    """The potential of one vehicle's field (N = 1) at ``points`` ``(P, 2)``, m, J
    ``(P,)``: ``evaluate(model, points, known).potential`` to the last bit (the same
    operations and numpy's pairwise sums, as :func:`field_sums`), in a compiled loop
    that keeps one row of per-disc terms instead of ``P x (M + V)`` of them (the stall
    test descends a few hundred points at a time over fields of up to
    :data:`MAX_DISCS` discs)."""
    if model.goal.shape[0] != 1:
        raise ValueError(f"potentials takes a model of one vehicle, got {model.goal.shape[0]}")
    points = np.ascontiguousarray(np.asarray(points, dtype=float).reshape(-1, 2))
    active = model.active(None if known is None else np.asarray(known, dtype=bool).reshape(1, -1))[0]
    out = np.empty(len(points))
    _potentials(points, model.goal[0], float(model.k_a[0]), float(model.d_l[0]), model.disc_centres[0],
                model.disc_radii[0], active, float(model.rep_quadratic[0]), float(model.rep_linear[0]),
                float(model.d_o[0]), model.obstacle_radii.shape[1], out)  # fmt: skip
    return out


@numba.njit(cache=True, nogil=True)
def _potentials(points, goal, ka, dl, centres, radii, active, a, b, reach, m, out):
    """The loop of :func:`potentials`: for each point the attraction's potential (eqs
    (10), (44)) and each counting disc's repulsion potential (eqs (7), (13) by the
    coefficients ``a``, ``b``), the real discs' and the virtual discs' each summed by
    numpy's pairwise sum, as :func:`_field_sums` does."""
    k_all = radii.shape[0]
    pot = np.empty(k_all)
    inv_reach = 1.0 / reach
    for p in range(points.shape[0]):
        px, py = points[p, 0], points[p, 1]
        ex, ey = px - goal[0], py - goal[1]
        d = np.sqrt(ex * ex + ey * ey)
        att_u = 0.5 * ka * d * d if d <= dl else ka * dl * (d - 0.5 * dl)
        for k in range(k_all):
            dx, dy = px - centres[k, 0], py - centres[k, 1]
            rho = np.sqrt(dx * dx + dy * dy) - radii[k]
            if active[k] and rho <= reach:
                u = 1.0 / max(rho, fields.RHO_MIN) - inv_reach
                pot[k] = (0.5 * a * u + b) * u
            else:
                pot[k] = 0.0
        total = att_u
        for part in range(2):  # the bounds as variables, as in _field_sums: a literal 0 would make numba compile
            lo, hi = (0, m) if part == 0 else (m, k_all)  # another _pairwise, whose cached copy crashed on loading
            total += _pairwise(pot, lo, hi - lo)
        out[p] = total


@dataclass(frozen=True)
class FieldSums:
    """What a vehicle flies by, summed over the discs: :func:`field_sums`'s result."""

    potential: np.ndarray
    """Total potential, J, ``(N,)``."""
    attraction: np.ndarray
    """Attraction, N, ``(N, 2)``."""
    repulsion: np.ndarray
    """The real obstacles' repulsion summed, N, ``(N, 2)``."""
    virtual: np.ndarray
    """The virtual obstacles' repulsion summed, N, ``(N, 2)``."""
    damping: np.ndarray
    """Damping ``-xi v``, N, ``(N, 2)``."""
    total: np.ndarray
    """Resultant force, N, ``(N, 2)``: attraction, repulsion, virtual repulsion and
    damping, summed in that order (as :attr:`FieldEval.total`)."""
    surface: np.ndarray
    """Distance from each vehicle to each real obstacle's surface, m, ``(N, M)`` (inf
    for padding): what sensing and the clearance read."""


def field_sums(model: FieldModel, points: np.ndarray, velocity: np.ndarray, active: np.ndarray) -> FieldSums:
    """The field of N vehicles at their ``points`` ``(N, 2)``, m, moving at
    ``velocity`` ``(N, 2)``, m/s, summed over the discs: what :func:`evaluate` gives
    (its potential, attraction, ``repulsion_sum``, ``virtual_sum``, damping and total),
    to about 1e-15 relative (the tests hold them to 1e-12), without the per-disc arrays.
    The laws (eqs (5)-(17), (44)-(53) as :mod:`apf_viz.planning.fields` has them) run in
    one compiled loop over vehicles and discs, in the same order of summation as numpy's
    (each force disc after disc; each potential by numpy's pairwise sum) but with
    reciprocals for some divisions, so the two differ in the last bits; the simulation
    uses this one, the arrows and the surfaces :func:`evaluate`. ``active`` ``(N, M + V)`` says which discs count
    (:meth:`FieldModel.active`)."""
    n, _ = model.disc_radii.shape
    m = model.obstacle_radii.shape[1]
    potential, out, surface = np.empty(n), np.empty((5, n, 2)), np.empty((n, m))
    _field_sums(np.ascontiguousarray(points, dtype=float), np.ascontiguousarray(velocity, dtype=float), model.goal,
                model.k_a, model.d_l, model.damping, model.disc_centres, model.disc_radii, active, model.obstacle_valid,
                model.rep_quadratic, model.rep_linear, model.d_o, m, potential, out, surface, 0, n)  # fmt: skip
    return FieldSums(potential, out[0], out[1], out[2], out[3], out[4], surface)


@numba.njit(cache=True, nogil=True)
def _pairwise(a: np.ndarray, lo: int, n: int) -> float:
    """numpy's pairwise sum of ``a[lo:lo + n]`` (``pairwise_sum`` in its umath loops):
    a plain sum under 8 terms, 8 running sums up to 128, halves beyond."""
    if n < 8:
        res = 0.0
        for i in range(n):
            res += a[lo + i]
        return res
    if n <= 128:
        r0, r1, r2, r3 = a[lo], a[lo + 1], a[lo + 2], a[lo + 3]
        r4, r5, r6, r7 = a[lo + 4], a[lo + 5], a[lo + 6], a[lo + 7]
        i = 8
        while i < n - (n % 8):
            r0 += a[lo + i]
            r1 += a[lo + i + 1]
            r2 += a[lo + i + 2]
            r3 += a[lo + i + 3]
            r4 += a[lo + i + 4]
            r5 += a[lo + i + 5]
            r6 += a[lo + i + 6]
            r7 += a[lo + i + 7]
            i += 8
        res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
        while i < n:
            res += a[lo + i]
            i += 1
        return res
    n2 = n // 2
    n2 -= n2 % 8
    return _pairwise(a, lo, n2) + _pairwise(a, lo + n2, n - n2)


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _field_sums(points, velocity, goal, k_a, d_l, damping, centres, radii, active, valid, quadratic, linear, d_o, m,
                potential, out, surface, lo, hi):  # fmt: skip
    """The loop of :func:`field_sums`: for each vehicle ``i``, the attraction of
    :func:`apf_viz.planning.fields.attraction`; for each disc ``k`` the law of
    :func:`apf_viz.planning.fields.repulsion` (``rho = |p - c| - r``, ``u = 1/rho_c -
    1/d_o``, ``U = (a u / 2 + b) u``, ``|F| = (a u + b) / rho_c^2`` along ``(p - c) / |p -
    c|``), the real discs' and the virtual discs' summed apart (the forces disc after
    disc, the potentials by numpy's pairwise sum); the damping; the sums. ``out[:, i]``
    holds attraction, repulsion, virtual, damping and total; ``surface[i, :m]`` the
    distances to the real surfaces; vehicles ``lo`` to ``hi - 1``. The divisions are
    taken as reciprocals (``1/rho_c`` once per disc), so the numbers agree with numpy's
    to about 1e-15 relative rather than to the bit."""
    k_all = radii.shape[1]
    pot = np.empty(k_all)
    for i in range(lo, hi):
        px, py = points[i, 0], points[i, 1]
        # Attraction (eqs (10)-(12), (44)-(47)).
        ex, ey = px - goal[i, 0], py - goal[i, 1]
        d = np.sqrt(ex * ex + ey * ey)
        ka, dl = k_a[i], d_l[i]
        if d <= dl:
            att_u = 0.5 * ka * d * d
            scale = ka
        else:
            att_u = ka * dl * (d - 0.5 * dl)
            scale = ka * dl / max(d, 1e-12)
        fx0, fy0 = -scale * ex, -scale * ey
        out[0, i, 0], out[0, i, 1] = fx0, fy0
        # Repulsion, real discs then virtual ones.
        a, b, reach = quadratic[i], linear[i], d_o[i]
        inv_reach = 1.0 / reach
        total_u = att_u
        fx_total, fy_total = fx0, fy0
        for part in range(2):
            lo_k, hi_k = (0, m) if part == 0 else (m, k_all)
            fx, fy, u_sum = 0.0, 0.0, 0.0
            for k in range(lo_k, hi_k):
                dx, dy = px - centres[i, k, 0], py - centres[i, k, 1]
                dist = np.sqrt(dx * dx + dy * dy)
                rho = dist - radii[i, k]
                if part == 0:
                    surface[i, k] = rho if valid[i, k] else np.inf
                in_range = active[i, k] and rho <= reach
                inv_rho = 1.0 / max(rho, fields.RHO_MIN)
                u = inv_rho - inv_reach
                pot_k = (0.5 * a * u + b) * u if in_range else 0.0
                pot[k] = pot_k
                u_sum += pot_k
                magnitude = (a * u + b) * (inv_rho * inv_rho) if in_range and rho > fields.RHO_MIN else 0.0
                scale = magnitude / max(dist, 1e-12)
                fx += scale * dx
                fy += scale * dy
            # numpy's pairwise sum is the plain one below 8 terms
            total_u += u_sum if hi_k - lo_k < 8 else _pairwise(pot, lo_k, hi_k - lo_k)
            out[1 + part, i, 0], out[1 + part, i, 1] = fx, fy
            fx_total += fx
            fy_total += fy
        potential[i] = total_u
        # Damping (eq (6)) and the resultant.
        xi = -damping[i]
        dx_, dy_ = xi * velocity[i, 0], xi * velocity[i, 1]
        out[3, i, 0], out[3, i, 1] = dx_, dy_
        out[4, i, 0], out[4, i, 1] = fx_total + dx_, fy_total + dy_


field_sums_loop = _field_sums
"""The compiled loop of :func:`field_sums`, for other compiled loops to call (the
simulation's control periods): its arguments are :func:`field_sums`'s arrays."""
