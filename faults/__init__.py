"""Fault plugins that change the MuJoCo plant while it flies, and the schedule applying them.

Kinds (registry names): ``loe``, ``invert``, ``invert-torque``, ``kf``, ``stuck`` (one rotor's
actuator), ``com``, ``mass`` (the body) and ``wind`` (the air). Build faults from the spec grammar with
:func:`parse_fault`; apply them with :class:`FaultSchedule`.
"""

from quadsim.faults import actuator, body, environment  # noqa: F401  (registration)
from quadsim.faults.base import Fault, ModelEdit, fault_class, kinds, register
from quadsim.faults.schedule import FaultSchedule
from quadsim.faults.spec import fault_from_table, parse_fault

__all__ = ["Fault", "FaultSchedule", "ModelEdit", "fault_class", "fault_from_table", "kinds", "parse_fault", "register"]
