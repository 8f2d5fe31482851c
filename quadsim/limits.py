"""The ranges of the scenario's numbers that size the work or divide, each with its reason
(docs/run.md, "Bounds"). No imports beyond the errors, so the vehicle checks and the rate
policy read the same numbers as the scenario without importing it."""

from __future__ import annotations

from quadsim.errors import ConfigError

#: [s] the longest flight: a day. An electric multirotor flies well under an hour on a battery;
#: a day at 1 kHz is 8.6e7 control steps, and the step count stays an exact integer (1e308 s
#: overflowed it).
MAX_DURATION = 86400.0
#: [m] the largest altitude change: 10 km, above any multirotor's service ceiling (a few km);
#: the linearised hover points and the reference stay far from overflow (1e308 overflowed the
#: discrete design).
MAX_CLIMB = 1e4
#: [s] the shortest climb: 1 ms. The quintic's velocity and acceleration grow as climb/climb_time
#: and climb/climb_time^2; a faster climb is a step the controllers cannot follow anyway.
MIN_CLIMB_TIME = 1e-3
#: [s] the physics step's range: 1 us to 0.1 s. Below 1 us a simulated second is more than 10^6
#: MuJoCo steps (minutes of wall time each); above 0.1 s the vehicle's attitude dynamics (tens of
#: ms) are not resolved and the discrete design of the controllers breaks down (MuJoCo's default
#: is 2 ms, the X-pro's 1 ms).
MIN_TIMESTEP = 1e-6
MAX_TIMESTEP = 0.1
#: [Hz] the control rate's range: 1 mHz (one command per 1000 s is an open loop) to 1 MHz (the
#: fastest physics step: the control period is a whole number of physics steps).
MIN_CONTROL_RATE = 1e-3
MAX_CONTROL_RATE = 1.0 / MIN_TIMESTEP
#: The most physics steps one flight may take: 10^8, about half an hour of one core at the
#: 10-20 us a closed-loop step costs (docs/speed.md); a day at 1 kHz fits. Beyond it, a larger
#: timestep or a shorter duration (or several flights) is the way.
MAX_PHYSICS_STEPS = 10**8

#: key -> (lowest, highest, unit, why not lower, why not higher) of the scenario's numbers beyond
#: their sign (``climb``: of its size).
BOUNDS: dict[str, tuple[float | None, float | None, str, str, str]] = {
    "duration": (None, MAX_DURATION, "s", "", "a day; a multirotor's battery lasts under an hour"),
    "climb": (None, MAX_CLIMB, "m", "", "above any multirotor's ceiling"),
    "climb_start": (None, MAX_DURATION, "s", "", "a day, the longest flight"),
    "climb_time": (MIN_CLIMB_TIME, MAX_DURATION, "s", "a faster climb is a step the controllers cannot follow",
                   "a day, the longest flight"),
    "control_rate": (MIN_CONTROL_RATE, MAX_CONTROL_RATE, "Hz", "one command per 1000 s is an open loop",
                     "the control period is whole physics steps, of at least 1 us"),
    "timestep": (MIN_TIMESTEP, MAX_TIMESTEP, "s",
                 "below 1 us a simulated second is over 10^6 MuJoCo steps; shorten the duration of a "
                 "fine-step study instead",
                 "above 0.1 s the vehicle's attitude dynamics are not resolved; MuJoCo's default is 2 ms"),
}


def check_physics_steps(duration: float, timestep: float, whose: str = "the") -> int:
    """The physics steps of a flight of ``duration`` [s] at ``timestep`` [s]; ConfigError naming
    both and the way forward if they exceed :data:`MAX_PHYSICS_STEPS`. ``whose`` names the
    timestep's source in the message ("the scenario's", "the model file's")."""
    steps = duration / timestep
    if not steps <= MAX_PHYSICS_STEPS:
        raise ConfigError(f"duration {duration:g} s at {whose} timestep {timestep:g} s is {steps:.3g} physics steps, "
                          f"more than {MAX_PHYSICS_STEPS:.0e} (about half an hour of one core); use a larger "
                          "--timestep or a shorter --duration (or split the flight)")
    return int(round(steps))
