"""quadsim: a MuJoCo flight testbed for fault-tolerant quadrotor control.

The true plant is the MJCF model in ``assets/draganfly_xpro``; controllers are designed on the
analytic hover linearisation of Souanef, Whidborne & Boubakir (2023), Eq. (8); faults edit the
MuJoCo model while it flies.
"""

from quadsim import mujoco_log as _mujoco_log
from quadsim.errors import ConfigError, ModelError, QuadsimError, SpecError
from quadsim.loop.numba_cache import heal_unreadable_entries

heal_unreadable_entries()  # a damaged numba cache entry is rebuilt, not fatal (numba is not imported here)

_mujoco_log.watch()  # MuJoCo's log never opens MUJOCO_LOG.TXT (installed when mujoco is imported)

from quadsim.rl import gym_ids as _gym_ids  # noqa: E402

_gym_ids.watch()  # quadsim/Hover-v0, quadsim/FaultRecovery-v0: registered when gymnasium is imported

__all__ = ["ConfigError", "ModelError", "QuadsimError", "SpecError"]
__version__ = "0.1.0"
