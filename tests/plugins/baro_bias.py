"""Example component with its own setting and a compiled sensing kernel: ``[sensors] baro_bias = B``
[m] makes the measured altitude read B more than the truth (a barometer offset), so a controller
holding the measured altitude on the reference flies B metres low. Not a fault: a setting of the
scenario, built by a registered builder that claims the key."""
import numpy as np
from numba import njit

from quadsim import components, frames

Z = frames.Z  # index of the NED down position in the paper-frame state


@njit(cache=True)
def biased(k, x, sd, p):
    """Sensing kernel (k, x, sd, p) -> x_measured: altitude up reads p[0] more (NED z reads less)."""
    out = x.copy()
    out[Z] = x[Z] - p[0]
    return out


class BaroBias(components.Component):
    hook = "sensing"

    def __init__(self, bias: float):
        self._p = np.array([float(bias)])

    def kernel(self):
        return components.Kernel(f"{__name__}:biased", self._p)


def _check(scenario):
    from quadsim.errors import ConfigError

    for key, value in scenario.sensor_params:
        if key == "baro_bias" and not (isinstance(value, (int, float)) and abs(value) <= 100):
            raise ConfigError(f"sensor setting baro_bias must be a number within +-100 m, got {value!r}")


@components.register(sensors=["baro_bias"], check=_check)
def build(ctx):
    bias = ctx.setting("baro_bias", 0.0)
    return [BaroBias(bias)] if bias else []
