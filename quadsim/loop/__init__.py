"""The flight loop: the step cycle and its hooks, the fused compiled step, the rollout and its result.

:mod:`~quadsim.loop.hooks` names the hooks in the order they run each control step;
:mod:`~quadsim.loop.components` is the registry that plant and sensing components fill;
:mod:`~quadsim.loop.rollout` flies a scenario; :mod:`~quadsim.loop.stepgen` fuses the compiled
kernels of one flight into one numba step.
"""
