"""Example plugin at the actuator hook: a fault kind that lets one rotor's control lag its command
by a first-order filter of time constant tau [s] (a sluggish ESC), in Python (the loop takes its
generic path, and says why)."""
import numpy as np

from quadsim import faults
from quadsim.faults.base import ROTOR, Key


@faults.register
class SlowRotor(faults.Fault):
    """``slow:rotor=R,tau=T``: rotor R's MuJoCo control follows its command with lag T [s]."""

    kind = "slow"
    hook = "actuator"
    example = "slow:rotor=1,tau=0.05@1"
    keys = {"rotor": ROTOR, "tau": Key(lambda t: 0 < t <= 10, "a time constant in (0, 10] s")}

    def reset(self, ctx):
        self._h = ctx.dt  # the actuator hook runs once per control step [s]
        self._state = None
        self._on = False

    def set_level(self, level):
        self._on = level > 0

    def actuate(self, k, t, ctrl, qvel, qfrc):
        i = self.rotor_index
        if self._state is None:
            self._state = float(ctrl[i])
        if not self._on:
            self._state = float(ctrl[i])
            return
        a = 1.0 - np.exp(-self._h / self.values["tau"])
        self._state += a * (ctrl[i] - self._state)
        ctrl[i] = self._state
