"""The vehicle: its MJCF model as quadsim reads and checks it (:mod:`~quadsim.vehicle.model`,
:mod:`~quadsim.vehicle.checks`), its physical parameters (:mod:`~quadsim.vehicle.params`) and the
paper's analytic model of it (:mod:`~quadsim.vehicle.analytic`, Eqs. (1)-(8))."""
