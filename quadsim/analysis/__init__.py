"""Numbers about models and flights: the analytic model against MuJoCo (``compare*``,
:mod:`~quadsim.analysis.open_loop`), design checks and margins, hover feasibility, flight metrics
and the speed benchmark. Library functions here return data; the commands that print them
(``compare``, ``design-check``, ``bench``) are in :mod:`quadsim.cli`."""
