"""What every part of the vehicle package shares: the :class:`Vehicle` record, the thresholds of
the checks, and small helpers that name MuJoCo objects. Nothing here reads or checks a file
(:mod:`quadsim.vehicle.model` loads, :mod:`quadsim.vehicle.checks` checks), so both can import it.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import mujoco
import numpy as np

from quadsim.vehicle.params import VehicleParams

RotorDirection = Literal["bidirectional", "unidirectional"]
N_ROTORS = 4

#: Condition number of the row-normalised mixing matrix above which a model is warned about
#: (1 for the X-pro's plus layout and for any symmetric X layout: its rows are orthogonal).
CONDITION_WARNING = 50.0
#: Hover margin (distance of the hover command to the nearest limit, as a fraction of the
#: command range) below which a model is warned about.
HOVER_MARGIN_WARNING = 0.10
#: Horizontal distance of the CoM from the rotors' centre, as a fraction of the mean arm
#: length, above which a model is warned about.
COM_OFFSET_WARNING = 0.01
#: Distances [m] below which a rotor counts as "at the centre of mass" / two rotors as "at one point".
MIN_ARM = 1e-3
MIN_SEPARATION = 1e-3
#: Relative singular-value tolerance of the mixing matrix's rank.
RANK_TOL = 1e-8
AXES = ("thrust", "roll", "pitch", "yaw")


@dataclass(frozen=True)
class Vehicle:
    """A compiled vehicle: the MuJoCo model, the ids quadsim needs, and its parameters.

    Attributes:
        model: the compiled MjModel (the plant; faults edit it in place).
        body_id: id of the free body.
        qpos_adr, qvel_adr: start of the free joint in qpos (7 entries) and qvel (6 entries).
        actuator_ids: (4,) actuator ids in rotor order 1-4.
        site_ids: (4,) rotor site ids in rotor order.
        params: the parameters read from ``model`` when it was loaded.
        source: the file it was loaded from.
        file_ctrl_range: (4, 2) the command limits as the file writes them [ctrl units].
        file_rotor_direction: "unidirectional" if the file's limits are one-way (lower limit
            >= 0 on every rotor), else "bidirectional".
        warnings: one-line warnings about what is odd but flyable (see :func:`check_vehicle`).
    """

    model: mujoco.MjModel
    body_id: int
    qpos_adr: int
    qvel_adr: int
    actuator_ids: np.ndarray
    site_ids: np.ndarray
    params: VehicleParams
    source: Path
    file_ctrl_range: np.ndarray | None = None
    file_rotor_direction: str = "bidirectional"
    warnings: tuple[str, ...] = ()

    @property
    def rotor_direction(self) -> str:
        return self.params.rotor_direction


def _name(model: mujoco.MjModel, obj: mujoco.mjtObj, i: int) -> str:
    return mujoco.mj_id2name(model, obj, i) or f"#{i}"


def _label(model: mujoco.MjModel, a: int) -> str:
    """``'rotor2'``, or ``actuator #1`` for an unnamed one (its MuJoCo id, 0-based: its place
    among the file's actuators)."""
    name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_ACTUATOR, int(a))
    return repr(name) if name else f"actuator #{int(a)}"


def _actuator(model: mujoco.MjModel, a: int) -> str:
    """``actuator 'x_moment'``, or ``actuator #1`` for an unnamed one."""
    label = _label(model, a)
    return label if label.startswith("actuator #") else f"actuator {label}"


def _rotor(model: mujoco.MjModel, acts: list[int], i: int) -> str:
    """``rotor 2 ('rotor2')``: a rotor by its number (1-4) and its actuator's name (or
    ``rotor 2 (actuator #1)`` when the actuator is unnamed)."""
    return f"rotor {i + 1} ({_label(model, acts[i])})"


def is_descendant(model: mujoco.MjModel, body: int, root: int) -> bool:
    """Whether ``body`` is ``root`` or lies in its subtree (every body does when root is the world, 0)."""
    while body > 0:
        if body == root:
            return True
        body = int(model.body_parentid[body])
    return root == 0 and body == 0
