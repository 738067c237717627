"""The checks every parameter table runs on its own fields, and the error they raise.

Each parameter table (:class:`~apf_viz.planning.PlannerParams`,
:class:`~apf_viz.vehicle.quadrotor.QuadrotorParams`, :class:`~apf_viz.vehicle.controller.ControllerParams`,
:class:`~apf_viz.worlds.params.SimParams`) is a frozen dataclass whose ``__post_init__`` calls
:func:`check_numbers` and then checks what ties its fields together. A failure is a
:class:`ParamError` that carries the offending key as data, so that the scene loader,
``--set`` and the GUI each name it their own way without parsing a message.

This module imports nothing else of the package: every table can use it.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import typing
from collections.abc import Iterable
from typing import Any

MAX_VALUE = 1e9
"""Largest magnitude of any parameter, in its own unit (SI: N/m, m, kg, s...). The
defaults are at most 17,500; every product the field, the controller and the rigid
body form from values this size stays far inside the floating-point range, where
``k_a = 1e300`` overflowed the controller and the vehicle never moved."""
MIN_POSITIVE = 1e-9
"""Smallest value of a parameter that must be positive (a mass, an inertia, a range):
below it, dividing by it overflows (a mass of 1e-300 kg did)."""


class ParamError(ValueError):
    """A parameter value that cannot be used: which key, what is wrong.

    ``str(error)`` reads ``"<key> <problem>"`` ("k_r must be finite and >= 0, got -5.0");
    callers that name a table or a file put their own prefix before :attr:`key`."""

    def __init__(self, key: str, problem: str):
        self.key = key
        """The parameter's field name (``"k_r"``)."""
        self.problem = problem
        """What is wrong, without the key ("must be finite and >= 0, got -5.0")."""
        super().__init__(f"{key} {problem}")

    def __reduce__(self):  # pickled as its own arguments: an error in a worker reaches the parent as itself
        return (type(self), (self.key, self.problem))


@functools.cache
def field_kinds(cls: type) -> dict[str, type]:
    """Each field of the dataclass ``cls`` by name: ``int`` or ``float``, read from its
    type hints (resolved, so ``from __future__ import annotations`` does not matter)."""
    hints = typing.get_type_hints(cls)
    kinds: dict[str, type] = {}
    for f in dataclasses.fields(cls):
        hint = hints[f.name]
        if hint not in (int, float):
            raise TypeError(f"{cls.__name__}.{f.name}: a parameter is an int or a float, not {hint!r}")
        kinds[f.name] = hint
    return kinds


def shown(value: Any, limit: int = 40) -> str:
    """``repr(value)``, cut to ``limit`` characters (an error line stays one short line)."""
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def too_large(value: int) -> str:
    """The problem with an integer beyond any float, said without printing it (Python
    refuses to print an integer of more than 4,300 digits)."""
    return f"is too large: an integer of about {int(value.bit_length() * 0.30103) + 1} digits"


def sci(x: float) -> str:
    """A power of ten as people write it: ``1e9``, ``1e-9``."""
    mantissa, _, exponent = f"{x:.0e}".partition("e")
    return f"{mantissa}e{int(exponent)}"


def printable(text: str) -> str:
    """``text`` with each character that is not printable (a control character, a line
    or paragraph separator) written as its escape (``\\x1b``, ``\\u2028``): an error line
    that quotes a key or a file name from a hostile file stays one line, and cannot
    steer the terminal."""
    if text.isprintable():
        return text
    return "".join(c if c.isprintable() else repr(c)[1:-1] for c in text)


def brief(text: str, limit: int = 120) -> str:
    """``text`` with its unprintable characters escaped (:func:`printable`), then its
    middle cut out if it is longer than ``limit`` characters (a file name in an error
    line keeps its start and its end). Escaped first, so that the escapes cannot make
    it longer than ``limit`` again."""
    text = printable(text)
    if len(text) <= limit:
        return text
    half = (limit - 3) // 2
    return text[:half] + "..." + text[len(text) - (limit - 3 - half) :]


def check_numbers(
    params: Any,
    *,
    may_be_inf: Iterable[str] = (),
    may_be_negative: Iterable[str] = (),
    positive: Iterable[str] = (),
) -> None:
    """Check that every field of the dataclass instance ``params`` holds a number of its
    kind (:func:`field_kinds`): an ``int`` field an integer, a ``float`` field a real
    number (``bool`` is neither), finite (but the fields in ``may_be_inf``, which may be
    ``+inf``) and at most :data:`MAX_VALUE` in magnitude (an ``int`` field counts
    things: its table bounds it), ``>= 0`` (but those in
    ``may_be_negative``) and, for those in ``positive``, at least
    :data:`MIN_POSITIVE`. Raises :class:`ParamError`."""
    infinite, negative, positives = set(may_be_inf), set(may_be_negative), set(positive)
    for name, kind in field_kinds(type(params)).items():
        value = getattr(params, name)
        if kind is int:
            if isinstance(value, bool) or not isinstance(value, int):
                raise ParamError(name, f"must be an integer, got {shown(value)}")
            if value.bit_length() > 1000:
                raise ParamError(name, too_large(value))
            if value < 0 and name not in negative:
                raise ParamError(name, f"must be >= 0, got {value}")
            continue
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ParamError(name, f"must be a number, got {shown(value)}")
        try:
            finite = math.isfinite(value)
        except OverflowError:  # an int beyond any float
            raise ParamError(name, too_large(int(value))) from None
        if math.isnan(value) or (not finite and not (name in infinite and value > 0)):
            raise ParamError(name, f"must be finite and >= 0, got {value!r}")
        if value < 0 and name not in negative:
            raise ParamError(name, f"must be finite and >= 0, got {value!r}")
        if finite and abs(value) > MAX_VALUE:
            raise ParamError(name, f"must be at most {sci(MAX_VALUE)} in size, got {value!r}")
        if name in positives and not value >= MIN_POSITIVE:
            raise ParamError(name, f"must be >= {sci(MIN_POSITIVE)}, got {value!r}")
