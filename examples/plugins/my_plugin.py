"""A complete quadsim plugin: a controller and a fault kind, in one file of your own."""
import numpy as np

from quadsim import controllers
from quadsim import faults
from quadsim.faults.base import ROTOR, Key


@controllers.register("hover-pd")
class HoverPD(controllers.Controller):
    """The LQR gains on the hover trim, in Python: u = u_eq + K_l x + K_g r [V^2]."""

    def __init__(self, design, gain: float = 1.0):
        super().__init__(design)
        self.gain = float(gain)

    def reset(self, x0):
        pass

    def compute(self, t, x, r):
        d = self.design
        return np.clip(d.u_eq + self.gain * (d.k_l @ x + d.k_g @ r), d.u_min, d.u_max)


@faults.register
class WeakRotor(faults.Fault):
    """``weak:rotor=R,factor=F``: the rotor's thrust and torque scaled by F (a model edit)."""

    kind = "weak"
    example = "weak:rotor=1,factor=0.8@1"
    keys = {"rotor": ROTOR, "factor": Key(lambda f: 0 <= f <= 1, "a factor in [0, 1]")}

    def edit(self, edit, level):
        edit.gear[self.rotor_index, :] *= 1.0 + (self.values["factor"] - 1.0) * level
