"""Example plugin at the command hook: a fault kind that adds a constant to one rotor's command
(an ESC calibration error). Python only, so the loop takes its generic path."""
from quadsim import faults
from quadsim.faults.base import ROTOR, Key


@faults.register
class CommandOffset(faults.Fault):
    """``offset:rotor=R,delta=D``: rotor R receives its command plus D [V^2]."""

    kind = "offset"
    hook = "command"
    example = "offset:rotor=1,delta=5@1"
    keys = {"rotor": ROTOR, "delta": Key(lambda d: abs(d) <= 100, "an offset within +-100 V^2")}

    def set_level(self, level):
        self.level_now = level

    def filter(self, k, t, u):
        if getattr(self, "level_now", 0.0) > 0:
            u[self.rotor_index] += self.values["delta"]
