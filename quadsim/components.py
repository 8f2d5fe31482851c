"""Plant and sensing components of your own: the public face of the loop's component registry.

A component sits at one hook of the step cycle (:data:`HOOKS`; :mod:`quadsim.loop.cycle` runs
them) and is built for a flight from the scenario's settings by a builder you register::

    from quadsim import components

    @components.register(sensors=["baro_bias"])
    def build(ctx):                                   # ctx: components.BuildContext
        bias = ctx.setting("baro_bias", 0.0)          # [sensors] baro_bias = 0.2 in a scenario
        return [BaroBias(bias)] if bias else []

    class BaroBias(components.Component):
        hook = "sensing"
        ...

The keys a builder claims (``plant=[...]`` for the ``[plant]`` table, ``sensors=[...]`` for
``[sensors]``) are its own: the scenario accepts them, and refuses keys nobody claims. A
component that acts every step offers a compiled :class:`Kernel` (a numba ``@njit`` function
with its hook's signature, :data:`KERNEL_SIGNATURES`, checked when the flight is built) to keep
the loop compiled, or implements its hook's Python method. Timed faults are components too;
they register with :func:`quadsim.faults.register` instead (``docs/plugins.md``).
"""

from quadsim.loop.components import BuildContext, register
from quadsim.loop.hooks import HOOKS, KERNEL_PARAMETERS, KERNEL_SIGNATURES, Component, FlightContext, Kernel

__all__ = ["HOOKS", "KERNEL_PARAMETERS", "KERNEL_SIGNATURES", "BuildContext", "Component", "FlightContext", "Kernel",
           "register"]
