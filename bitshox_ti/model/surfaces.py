"""Driving surfaces: a closed set, each with a friction multiplier and a display colour.

The multiplier scales a tire's own friction coefficient μ (spec §4.3: μ = tire friction × surface
friction). Dry tarmac is the reference (1.0); the others are the ratio of typical peak tire-road
friction coefficients on that surface to dry asphalt (≈ 0.9-1.0), in the ranges commonly quoted in
vehicle-dynamics references (Wong, *Theory of Ground Vehicles*, 4th ed., §1.3, table of average
peak/sliding coefficients; Bosch *Automotive Handbook*, tire-road friction table):
gravel/loose surface ≈ 0.55-0.65, mud ≈ 0.4-0.5, grass ≈ 0.35-0.5, packed snow ≈ 0.2-0.3,
ice ≈ 0.05-0.1; wet asphalt ≈ 0.5-0.8 of dry.

The sim model's tires use a Magic Formula coefficient set per surface (``MAGIC_FORMULA``, see
``pacejka``) and a rolling-resistance coefficient (``ROLLING_RESISTANCE``); sources beside each.
"""

from __future__ import annotations

import enum

import numpy as np


class Surface(enum.IntEnum):
    """Surface ids stored per terrain cell (int32)."""

    TARMAC = 0
    GRAVEL = 1
    SNOW = 2
    ICE = 3
    MUD = 4
    GRASS = 5
    WET_TARMAC = 6

    @classmethod
    def parse(cls, value: "Surface | str | int", *, field: str = "surface") -> "Surface":
        """A Surface from its name (case-insensitive), id or member; ValueError names the value."""
        if isinstance(value, Surface):
            return value
        if isinstance(value, str):
            try:
                return cls[value.strip().upper()]
            except KeyError:
                pass
        elif isinstance(value, (int, np.integer)) and not isinstance(value, bool):
            try:
                return cls(int(value))
            except ValueError:
                pass
        raise ValueError(f"{field}={value!r}: unknown surface; allowed: {surface_names()} or ids 0-{len(cls) - 1}")


# Friction multiplier relative to dry tarmac, indexed by Surface id (see module docstring).
FRICTION = np.array([1.0, 0.6, 0.3, 0.1, 0.45, 0.45, 0.7], dtype=np.float32)

# Display colours (sRGB, 0-255), indexed by Surface id.
COLOR = np.array(
    [
        [70, 70, 75],  # tarmac
        [160, 140, 110],  # gravel
        [235, 240, 245],  # snow
        [190, 225, 245],  # ice
        [100, 75, 50],  # mud
        [80, 140, 60],  # grass
        [45, 50, 60],  # wet tarmac
    ],
    dtype=np.uint8,
)

# Sim model: Magic Formula B, C, D, E per surface id (pacejka.magic_formula), one set for the
# longitudinal (slip ratio κ) and lateral (tan α) curves. D is the peak friction coefficient.
#   [mw]     MathWorks Simscape, "Tire-Road Interaction (Magic Formula)", table of typical
#            coefficients: dry tarmac 10, 1.9, 1, 0.97; wet tarmac 12, 2.3, 0.82, 1; snow 5, 2, 0.3, 1;
#            ice 4, 2, 0.1, 1.
#   [wong]   J. Y. Wong, *Theory of Ground Vehicles*, 4th ed. (2008), §1.3, table of average peak / sliding
#            coefficients of road adhesion: gravel 0.6 / 0.55; earth road (wet) 0.55 / 0.4-0.5.
#   [noon]   R. K. Noon, *Engineering Analysis of Vehicular Accidents* (CRC, 1994), via
#            support.precisionmining.com "Appendix 3: coefficient of traction": wet grassy field 0.20.
#   [soil]   Terramechanics (Wong, part II, Janosi-Hanamoto shear law): a tire on soft soil reaches
#            its peak traction only after the soil shears over a distance, at larger slip than on
#            a road (typical value: peak slip 0.3 on mud, 0.25 on loose gravel).
# No source gives B, C, E for gravel, mud or grass; those rows are derived: D is the cited peak μ,
# E = 1 as in [mw]'s low-grip sets (past the peak the curve levels off at D·sin(C·atan(π/2)),
# so a spinning or locked tire keeps a sliding force), and B, C put the peak at the slip x_p and
# y(1)/D (a locked wheel, κ = −1) at the cited sliding/peak ratio:
#   gravel: D 0.60, sliding 0.55 [wong] (ratio 0.917), x_p 0.25 [soil] -> B 5.4, C 2.1
#           (peak at 0.247, locked 0.549, cornering stiffness B·C·D = 6.8 per rad, a third of
#           dry tarmac's 19);
#   mud:    earth road (wet): D 0.55, sliding 0.45 [wong] (mid of 0.4-0.5, ratio 0.818), x_p 0.30
#           [soil] -> B 3.2, C 2.4 (peak at 0.301, locked 0.455, B·C·D 4.2);
#   grass:  D 0.40 (dry mown grass; typical value, not confirmed), sliding 0.28 (ratio 0.7, between
#           [noon]'s wet grass 0.20 and dry grass; typical value), x_p 0.15 (a firm surface under a
#           slippery film, as wet tarmac or snow; typical value) -> B 6.0, C 2.5 (peak at 0.148,
#           locked 0.276, B·C·D 6.0).
MAGIC_FORMULA = np.array(
    [
        [10.0, 1.9, 1.0, 0.97],  # tarmac (dry) [mw]
        [5.4, 2.1, 0.60, 1.0],  # gravel: derived from [wong] (above)
        [5.0, 2.0, 0.3, 1.0],  # snow [mw]
        [4.0, 2.0, 0.1, 1.0],  # ice [mw]
        [3.2, 2.4, 0.55, 1.0],  # mud: derived from [wong] (above)
        [6.0, 2.5, 0.40, 1.0],  # grass: derived (above)
        [12.0, 2.3, 0.82, 1.0],  # wet tarmac [mw]
    ],
    dtype=np.float64,
)

# Rolling-resistance coefficient c_rr per surface id (aero.rolling_torque).
#   [etb]     engineeringtoolbox.com, "Rolling Resistance": ordinary car tires on concrete or new
#             asphalt 0.01-0.015; car tire on solid sand, loose worn gravel or medium hard soil 0.04-0.08.
#   [carvill] J. Carvill, *Mechanical Engineer's Data Handbook* (1993), via support.precisionmining.com
#             "Appendix 4: rolling resistance": new asphalt/concrete 0.01, loose worn gravel 0.04,
#             medium hard soil 0.08.
ROLLING_RESISTANCE = np.array(
    [
        0.013,  # tarmac: [etb] 0.01-0.015
        0.04,  # gravel: loose gravel [carvill] [etb]
        0.03,  # snow: packed snow (typical value, not confirmed)
        0.013,  # ice: the tire's own hysteresis, as on tarmac (typical value)
        0.08,  # mud: medium hard soil [carvill], upper end of [etb]
        0.08,  # grass: turf over soil, as medium hard soil [carvill] (typical value)
        0.013,  # wet tarmac: as dry [etb] (typical value; water adds a little at speed)
    ],
    dtype=np.float64,
)

assert len(FRICTION) == len(COLOR) == len(MAGIC_FORMULA) == len(ROLLING_RESISTANCE) == len(Surface)


def magic_formula_peak(b: float, c: float, e: float) -> float:
    """The slip x > 0 where D·sin(C·atan(B·x − E·(B·x − atan(B·x)))) peaks: C·atan(u) = π/2,
    u = B·x − E·(B·x − atan(B·x)) (increasing in x for E <= 1), solved by bisection; inf when
    C <= 1 (the curve never turns down)."""
    if c <= 1.0:
        return float("inf")
    target = np.tan(np.pi / (2.0 * c))
    lo, hi = 0.0, 1.0
    u = lambda x: b * x - e * (b * x - np.arctan(b * x))  # noqa: E731
    while u(hi) < target:
        hi *= 2.0
    for _ in range(100):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if u(mid) < target else (lo, mid)
    return 0.5 * (lo + hi)


def tire_table() -> np.ndarray:
    """(n_surfaces, layout.TIRE_T) float32: B, C, D, E, peak slip, c_rr per surface id."""
    peaks = [magic_formula_peak(b, c, e) for b, c, _d, e in MAGIC_FORMULA]
    return np.column_stack([MAGIC_FORMULA, peaks, ROLLING_RESISTANCE]).astype(np.float32)


def surface_names() -> list[str]:
    return [s.name.lower() for s in Surface]
