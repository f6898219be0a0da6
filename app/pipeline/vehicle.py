"""What the pipeline knows of a vehicle: its wheel names, its ABS sensor, its rolling radius.

Every other module (and the service) takes these from here, so there is one definition of each.
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Literal, get_args

import numpy as np
from numpy.typing import NDArray

# Front left, front right, rear left, rear right: the order of eq. (5.2). The type is what the
# API's schemas accept; the tuple is the same names in that order.
WheelName = Literal["FL", "FR", "RL", "RR"]
WHEELS: tuple[str, ...] = get_args(WheelName)

# When nothing better is known: a mid-size car's 195/65 R15 rolls on ~0.31 m.
DEFAULT_ROLLING_RADIUS_M = 0.31


@dataclass(frozen=True)
class AbsSpec:
    """ABS sensor of Table 5.2: teeth, counter clock period and counter width."""

    teeth: int = 48
    clock_period_s: float = 0.4e-6
    counter_bits: int = 16

    def describe(self) -> str:
        return f"{self.teeth} teeth, {self.clock_period_s * 1e6:g} µs clock"


TESTVEHICLE_1 = AbsSpec(teeth=48, clock_period_s=0.4e-6, counter_bits=16)  # Volvo V70
TESTVEHICLE_2 = AbsSpec(teeth=43, clock_period_s=1.66e-6, counter_bits=16)  # Volvo V40
# The specs a drive is tried against when its declared one does not fit (`speccheck`).
KNOWN_SPECS: Mapping[str, AbsSpec] = {
    "Table 5.2 testvehicle 1": TESTVEHICLE_1,
    "Table 5.2 testvehicle 2": TESTVEHICLE_2,
}

_TIRE_SIZE = re.compile(r"(\d{3})\s*/\s*(\d{2})\s*Z?R\s*(\d{2})", re.IGNORECASE)


def rolling_radius_from_tire(tire: str | None) -> float | None:
    """Dynamic rolling radius (m) from an ISO tire size in `tire`, e.g. "Conti 195/65 R15".

    Radius = rim / 2 + 0.93 x sidewall height: a loaded tire rolls on a few % less than its
    free radius. 195/65 R15 gives 0.308 m; None when `tire` holds no size.

    >>> rolling_radius_from_tire("Conti Premium Contact 195/65 R15")
    0.308
    """
    match = _TIRE_SIZE.search(tire or "")
    if match is None:
        return None
    width_mm, aspect, rim_in = (int(g) for g in match.groups())
    radius_mm = rim_in * 25.4 / 2 + 0.93 * width_mm * aspect / 100
    return round(radius_mm / 1000, 3)


def speed_kmh(speed_rad_s: NDArray[np.float64], rolling_radius_m: float) -> NDArray[np.float64]:
    """Vehicle speed from a wheel's angular speed: v = omega r (5.1), in km/h."""
    return np.asarray(speed_rad_s, dtype=np.float64) * (rolling_radius_m * 3.6)
