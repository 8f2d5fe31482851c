"""Faults of the vehicle body: centre-of-mass shift (Eq. 19) and mass change (payload)."""

from __future__ import annotations

import math

import numpy as np

from quadsim.faults.base import Fault, Key, ModelEdit, register, scaled
from quadsim.frames import T_FLIP

#: Largest CoM shift [m] and mass factor a spec may give: far beyond any vehicle, and small
#: enough that the edited mass, inertia and moment arms stay finite in the hover check's maths.
MAX_SHIFT = 1e3
MAX_MASS_FACTOR = 1e6
#: Smallest mass factor: a thousandth. The airframe, motors and battery are most of a
#: multirotor's mass, so no payload drop leaves less; a factor of 1e-300 underflowed the mass
#: and inertia MuJoCo integrates (its warnings, then "vehicle has no mass" after the flight).
MIN_MASS_FACTOR = 1e-3
_SHIFT = Key(lambda v: abs(v) <= MAX_SHIFT, f"a distance in metres, |d| <= {MAX_SHIFT:g}", default=0.0)


@register
class CentreOfMassShift(Fault):
    """``com:dx=..,dy=..,dz=..``: the centre of mass moves by (dx, dy, dz) in body FRD [m], each
    at most 1000 m in size.

    The moment arms of Eq. (19) become l -+ delta. MuJoCo reads a run-time ``body_ipos`` edit
    only after ``mj_setConst``, which the schedule calls (the body is declared simple="false").
    """

    kind = "com"
    example = "com:dx=0.05,dy=0,dz=0@1"
    keys = {"dx": _SHIFT, "dy": _SHIFT, "dz": _SHIFT}

    def edit(self, edit: ModelEdit, level: float) -> None:
        shift_frd = np.array([self.values["dx"], self.values["dy"], self.values["dz"]])
        edit.com_shift_flu += level * (T_FLIP @ shift_frd)


@register
class MassChange(Fault):
    """``mass:factor=F``: vehicle mass and inertia scaled by F in [0.001, 1e6] (e.g. 1.2 = 20 %
    payload; below a thousandth is no vehicle: :data:`MIN_MASS_FACTOR`)."""

    kind = "mass"
    example = "mass:factor=1.2@1"
    keys = {"factor": Key(lambda f: MIN_MASS_FACTOR <= f <= MAX_MASS_FACTOR and math.isfinite(f),
                          f"a factor in [{MIN_MASS_FACTOR:g}, {MAX_MASS_FACTOR:g}] (the airframe is most of "
                          "the mass: no payload drop leaves less than a thousandth)")}

    def edit(self, edit: ModelEdit, level: float) -> None:
        edit.mass_factor *= scaled(level, self.values["factor"])
