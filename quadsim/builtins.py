"""The built-in plant and sensing components, registered by importing them.

Each component module registers itself with :mod:`quadsim.loop.components` (its builder, its
settings checker, its ``[plant]`` keys) when it is imported; this module imports them in the
order their builders run: sensor noise, the actuators (motor, delay, rotor inertia), the
sensors and estimator, the air (whose rotor drag acts after the motor), the lighter physics
(integrator, contacts). :mod:`quadsim.scenario`
imports it, so every flight has them.
"""

from quadsim.sensing import noise  # noqa: F401  (registration, first: white noise before the sensors)
from quadsim.plant import actuators  # noqa: F401  (registration: motor, delay, rotor inertia)
from quadsim.sensing import sensors  # noqa: F401  (registration: sensors and estimator)
from quadsim.plant import air  # noqa: F401  (registration; after the actuators: the rotor drag follows the motor)
from quadsim.plant import light  # noqa: F401  (registration: integrator, contacts off while airborne)
