"""Colours the app, the figures and the videos share, and the distance between two colours.

The force arrows are drawn in :data:`ARROW_PAINT` and show as :data:`ARROW_COLORS`
(lit and tone-mapped by the browser); each planner's colour
(:attr:`apf_viz.planning.Planner.color`) is at least :data:`MIN_DELTA_E` from every
one of both, by the CIE 1976 colour difference in CIE L*a*b* (:func:`delta_e`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

ARROW_PAINT: dict[str, tuple[int, int, int]] = {
    "attraction": (0, 160, 10),
    "repulsion": (215, 10, 0),
    "virtual": (80, 28, 135),
    "navigation": (0, 110, 210),
    "total": (255, 150, 0),
}
"""The colours given to the force arrows' material, by force."""
ARROW_COLORS: dict[str, tuple[int, int, int]] = {
    "attraction": (81, 200, 78),
    "repulsion": (229, 60, 29),
    "virtual": (158, 97, 191),
    "navigation": (70, 150, 230),
    "total": (225, 199, 70),
}
"""The colours the force arrows show, by force (the legend shows them): those of
:data:`ARROW_PAINT` lit from above and tone-mapped (ACES) by the browser's renderer,
measured in headless Chromium on the arrows' shafts from the app's first view. Lighting
lifts every channel (no arrow is darker than about 70 in any channel), so a colour
given as the legend's came out paler: the red (231, 76, 60) rendered pink. The
navigation arrow's colour is estimated from that lift, not measured."""
MIN_DELTA_E = 40.0
"""The least CIE76 distance between a planner's colour and any arrow's."""

_D65 = (0.95047, 1.0, 1.08883)
"""The D65 white point, XYZ (Y = 1)."""
_M = ((0.4124564, 0.3575761, 0.1804375), (0.2126729, 0.7151522, 0.0721750), (0.0193339, 0.1191920, 0.9503041))
"""Linear sRGB to XYZ (D65)."""


def lab(rgb: Sequence[float]) -> tuple[float, float, float]:
    """CIE L*a*b* (D65) of an sRGB colour given as 0-255 per channel: L* in [0, 100].
    (255, 0, 0) is (53.24, 80.09, 67.20)."""

    def linear(c: float) -> float:
        c = c / 255.0
        return c / 12.92 if c <= 0.04045 else ((c + 0.055) / 1.055) ** 2.4

    r, g, b = (linear(float(c)) for c in rgb[:3])
    xyz = [(m[0] * r + m[1] * g + m[2] * b) / w for m, w in zip(_M, _D65, strict=True)]
    d = 6.0 / 29.0

    def f(t: float) -> float:
        return math.copysign(abs(t) ** (1.0 / 3.0), t) if t > d**3 else t / (3 * d * d) + 4.0 / 29.0

    fx, fy, fz = (f(t) for t in xyz)
    return 116.0 * fy - 16.0, 500.0 * (fx - fy), 200.0 * (fy - fz)


def delta_e(a: Sequence[float], b: Sequence[float]) -> float:
    """The CIE 1976 colour difference of two sRGB colours (0-255): the Euclidean
    distance of their L*a*b*; about 2.3 is just noticeable, 40 plainly another colour."""
    return math.dist(lab(a), lab(b))


def nearest_arrow(rgb: Sequence[float]) -> tuple[str, float]:
    """The force arrow whose colour (painted or as shown) is nearest ``rgb``, and how near (CIE76)."""
    pairs = [(k, delta_e(rgb, c)) for colours in (ARROW_COLORS, ARROW_PAINT) for k, c in colours.items()]
    return min(pairs, key=lambda kc: kc[1])
