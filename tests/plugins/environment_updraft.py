"""Example plugin at the environment hook: a fault kind for a steady updraft, written as an edit
of the air (ModelEdit.wind_ned, NED: up is negative z) like the built-in wind."""
from quadsim import faults
from quadsim.faults.base import Key


@faults.register
class Updraft(faults.Fault):
    """``updraft:speed=S``: the air rises at S [m/s] (density 1.204 kg/m^3)."""

    kind = "updraft"
    hook = "environment"
    example = "updraft:speed=4@1"
    keys = {"speed": Key(lambda s: 0 <= s <= 50, "a speed in [0, 50] m/s")}

    def edit(self, edit, level):
        edit.wind_ned[2] -= level * self.values["speed"]
        edit.density = 1.204
