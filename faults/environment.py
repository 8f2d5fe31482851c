"""Faults of the air around the vehicle (the loop's environment hook).

``wind:vx=..,vy=..,vz=..[,density=..]@START[-END]``: while active, the air moves with the
velocity (vx, vy, vz) [m/s] in the NED world (the direction the air moves toward: a wind *from*
the north is vx < 0), written to MuJoCo's ``opt.wind`` (z-up world), and MuJoCo's fluid model
acts with the air density ``density`` [kg/m^3] (default 1.204, sea level at 20 C) on the
vehicle's bodies (their inertia boxes, or the geoms' ``fluidshape`` where the model sets one).
Outside the fault the model's own air (the X-pro's file: none) is restored. With a ramp the
velocity grows linearly over the ramp; several wind faults add up.

``gust:intensity=W20[,speed=V,altitude=H,density=..]@START[-END]``: Dryden turbulence
(MIL-F-8785C, low altitude; :mod:`quadsim.plant.dryden`) added to the steady wind, seeded by the
flight's generator. ``intensity`` is W20 [m/s], the mean wind at 20 ft that sets the turbulence
level (the specification's light, moderate and severe: 7.7, 15.4 and 23.1 m/s); ``speed`` [m/s]
the speed V at which the turbulence is carried past the vehicle, at least 1 m/s
(:data:`MIN_GUST_SPEED`; 0, the default: the steady wind's speed at START, with the same floor);
``altitude`` [m] the height the scale lengths are taken at (10-1000 ft, default 10 ft = 3.048 m).
The longitudinal component lies along the steady wind at START (north if there is none), the
lateral one across it, the vertical one down. A ramp fades the turbulence in. The schedule only
gives the air its density while a gust blows; the turbulent velocity itself is written every
step by :class:`quadsim.plant.air.AirWind`, which the scenario's builder makes from the gust specs
(environment faults are model edits to the schedule, which runs no kernel of theirs).

Without the air model (:mod:`quadsim.plant.air`), the drag acts only while a wind or gust fault does,
at the largest density they give. With it (``[plant] density`` / ``rotor_drag``), the air's
density is the ``[plant]`` one for the whole flight and these faults' ``density`` keys do not
apply.
"""

from __future__ import annotations

import math

import numpy as np

from quadsim.faults.base import Fault, Key, ModelEdit, register

#: [kg/m^3] air density of a wind fault that gives none (ISA sea level, 20 C).
AIR_DENSITY = 1.204
#: [m/s] the largest wind speed per axis a spec may ask for (a hurricane is ~70 m/s).
MAX_WIND = 100.0
#: [m/s] the largest gust W20 (the specification's severe turbulence is 23 m/s).
MAX_INTENSITY = 50.0
#: [m/s] the least convection speed of a gust. Taylor's frozen-turbulence hypothesis, on which
#: the Dryden filters rest, needs the air carried past the vehicle faster than the turbulence
#: evolves; the time constants are L / V, so as V -> 0 they grow without bound (1e-100 m/s made
#: filters scipy could not discretise and no turbulence at all; 1e-300 m/s overflowed). The
#: default speed (the steady wind's) has the same floor.
MIN_GUST_SPEED = 1.0
#: [kg/m^3] the densest air a spec may ask for: ~80 times sea level's 1.204 and more than the
#: atmosphere at Venus's surface (~65 kg/m^3). MuJoCo's fluid forces grow with the density: far
#: beyond it (1e300) they overflow, and ``quadsim compare --air`` divided by zero.
MAX_DENSITY = 100.0
#: [m] the Dryden low-altitude model's altitudes (10-1000 ft).
GUST_ALTITUDES = (3.048, 304.8)

_SPEED = Key(lambda v: abs(v) <= MAX_WIND, f"a speed in m/s within +-{MAX_WIND:g}", default=0.0)
_DENSITY = Key(lambda d: 0.0 < d <= MAX_DENSITY and math.isfinite(d),
               f"a density in (0, {MAX_DENSITY:g}] kg/m^3", default=AIR_DENSITY)


@register
class Wind(Fault):
    """``wind:vx=..,vy=..,vz=..,density=..``: a steady wind, NED [m/s] (see the module)."""

    kind = "wind"
    example = "wind:vx=-3,vy=1,vz=0,ramp=2@1-6"
    hook = "environment"
    keys = {"vx": _SPEED, "vy": _SPEED, "vz": _SPEED, "density": _DENSITY}

    @property
    def velocity_ned(self) -> np.ndarray:
        """(3,) the full wind velocity [m/s], NED."""
        return np.array([self.values["vx"], self.values["vy"], self.values["vz"]])

    def edit(self, edit: ModelEdit, level: float) -> None:
        edit.wind_ned += level * self.velocity_ned
        edit.density = max(edit.density or 0.0, self.values["density"])


@register
class Gust(Fault):
    """``gust:intensity=W20,speed=V,altitude=H,density=..``: Dryden turbulence (see the module)."""

    kind = "gust"
    example = "gust:intensity=15.4,speed=3@1-6"
    hook = "environment"
    keys = {
        "intensity": Key(lambda w: 0.0 < w <= MAX_INTENSITY,
                         f"a W20 wind speed in (0, {MAX_INTENSITY:g}] m/s"),
        "speed": Key(lambda v: v == 0.0 or MIN_GUST_SPEED <= v <= MAX_WIND,
                     f"a convection speed in [{MIN_GUST_SPEED:g}, {MAX_WIND:g}] m/s (Dryden's frozen "
                     "turbulence needs the air carried past), or 0 for the steady wind's", default=0.0),
        "altitude": Key(lambda h: GUST_ALTITUDES[0] <= h <= GUST_ALTITUDES[1],
                        f"an altitude in [{GUST_ALTITUDES[0]}, {GUST_ALTITUDES[1]}] m (10-1000 ft)",
                        default=GUST_ALTITUDES[0]),
        "density": _DENSITY,
    }

    def edit(self, edit: ModelEdit, level: float) -> None:
        # The velocity is the turbulence component's (quadsim.plant.air.AirWind); the schedule gives
        # the air its density while the gust blows, as for a wind.
        edit.density = max(edit.density or 0.0, self.values["density"])
