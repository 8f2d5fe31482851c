"""Example of the least a fault kind needs: a kind, its keys and an edit (no example spec)."""
from quadsim import faults
from quadsim.faults.base import ROTOR


@faults.register
class HalfThrust(faults.Fault):
    """``half:rotor=R``: rotor R's thrust and torque halved (a model edit of its gear)."""

    kind = "half"
    keys = {"rotor": ROTOR}

    def edit(self, edit, level):
        edit.gear[self.rotor_index] *= 1.0 - 0.5 * level

