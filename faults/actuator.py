"""Faults of one rotor's actuator: they scale entries of its MuJoCo gear.

The gear of rotor i is ``[0 0 k_f 0 0 s k_tau]`` in its site frame (FLU): thrust k_f u along
body z and reaction torque s k_tau u. Scaling the whole gear scales rotor i's column of the
mixing matrix, Eq. (6); scaling entries 0-2 only changes its thrust, 3-5 only its torque.
At level l the scale moves linearly from 1 to its full value: 1 + (full - 1) l.
"""

from __future__ import annotations

import numpy as np

from quadsim.faults import kernels
from quadsim.faults.base import ROTOR, Fault, Key, ModelEdit, register, scaled
from quadsim.loop.hooks import Kernel


@register
class LossOfEffectiveness(Fault):
    """``loe:rotor=R,factor=F``: thrust and torque scaled by F in [0, 1] (0 = dead rotor)."""

    kind = "loe"
    example = "loe:rotor=2,factor=0.3@4-6"
    keys = {"rotor": ROTOR, "factor": Key(lambda f: 0.0 <= f <= 1.0, "a factor in [0, 1]")}

    def edit(self, edit: ModelEdit, level: float) -> None:
        edit.gear[self.rotor_index, :] *= scaled(level, self.values["factor"])


@register
class Inversion(Fault):
    """``invert:rotor=R[,factor=F]``: thrust and torque change sign, scaled by F > 0 (default 1).

    The paper's case (b) is ``invert:rotor=1,factor=0.5``: 50 % loss with inversion.
    """

    kind = "invert"
    example = "invert:rotor=1,factor=0.5@13"
    keys = {"rotor": ROTOR, "factor": Key(lambda f: f > 0.0, "a factor > 0", default=1.0)}

    def edit(self, edit: ModelEdit, level: float) -> None:
        edit.gear[self.rotor_index, :] *= scaled(level, -self.values["factor"])


@register
class TorqueInversion(Fault):
    """``invert-torque:rotor=R``: only the rotor's reaction torque changes sign."""

    kind = "invert-torque"
    example = "invert-torque:rotor=3@2"
    keys = {"rotor": ROTOR}

    def edit(self, edit: ModelEdit, level: float) -> None:
        edit.gear[self.rotor_index, 3:6] *= scaled(level, -1.0)


@register
class ThrustCoefficient(Fault):
    """``kf:rotor=R,factor=F``: thrust coefficient k_f scaled by F (may be negative: blade damage,
    Section 3.2); the reaction torque is unchanged."""

    kind = "kf"
    example = "kf:rotor=4,factor=-0.5,ramp=1@2"
    keys = {"rotor": ROTOR, "factor": Key(lambda f: True, "a finite factor")}

    def edit(self, edit: ModelEdit, level: float) -> None:
        edit.gear[self.rotor_index, 0:3] *= scaled(level, self.values["factor"])


@register
class StuckRotor(Fault):
    """``stuck:rotor=R``: the rotor's command is frozen at its value at the fault's start (a
    command-hook fault: :func:`quadsim.faults.kernels.hold`)."""

    kind = "stuck"
    example = "stuck:rotor=1@1"
    hook = "command"
    keys = {"rotor": ROTOR}
    supports_ramp = False

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self._p = np.array([self.rotor_index, kernels.HOLD_OFF, 0.0])

    def kernel(self) -> Kernel:
        return Kernel("quadsim.faults.kernels:hold", self._p)

    def set_level(self, level: float) -> None:
        if level <= 0.0:
            self._p[kernels.HOLD_STATE] = kernels.HOLD_OFF
        elif self._p[kernels.HOLD_STATE] == kernels.HOLD_OFF:
            self._p[kernels.HOLD_STATE] = kernels.HOLD_CAPTURE

    def fixed_commands(self) -> dict[int, float]:
        if self._p[kernels.HOLD_STATE] == kernels.HOLD_ON:
            return {self.rotor_index: float(self._p[kernels.HOLD_VALUE])}
        return {}
