"""References: what a flight tracks, a plugin kind like controllers and faults.

Kinds (registry names, in order): ``climb`` (the paper's, the default), ``hover``, ``circle``,
``lissajous``, ``waypoints``, ``csv``. A plugin adds one with ``@references.register("name")`` on a
:class:`Reference` subclass; :func:`make` builds one from its keys, :func:`of_scenario` a
scenario's. See docs/references.md.
"""

from quadsim.references.base import (DEFAULT, Flat, Reference, keys_of, make, of_scenario,  # noqa: I001
                                     reference_class, register, registered)
from quadsim.references import climb, hover, periodic, waypoints, sampled  # noqa: F401  (registration, in order)
from quadsim.references.spec import parse_reference

__all__ = ["DEFAULT", "Flat", "Reference", "keys_of", "make", "of_scenario", "parse_reference", "reference_class",
           "register", "registered"]
