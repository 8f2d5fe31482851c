"""Example plugin at the sensing hook: a fault kind that biases the measured north position (a
mocap calibration error). The controller then holds the *measured* X on the reference, so the
vehicle settles ``dx`` metres south of it."""
import numpy as np

from quadsim import faults
from quadsim.faults.base import Key
from quadsim import frames


@faults.register
class PositionBias(faults.Fault):
    """``xbias:dx=D``: the measured X (NED north) [m] reads D more than the truth."""

    kind = "xbias"
    hook = "sensing"
    example = "xbias:dx=0.2@1"
    keys = {"dx": Key(lambda d: abs(d) <= 10, "a bias within +-10 m")}

    def set_level(self, level):
        self.level_now = level

    def sense(self, k, t, x):
        out = np.array(x)
        out[frames.X] += getattr(self, "level_now", 0.0) * self.values["dx"]
        return out
