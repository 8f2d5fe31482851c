"""The worker: one configuration flown (in a pool process or on a Dask worker), with its wind."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from quadsim.campaign.spec import config_key
from quadsim.campaign.summary import recovered
from quadsim.errors import one_line
from quadsim.scenario import scenario_from_dict

#: Which flown rollouts ``--save-rrd`` records.
RECORD_CHOICES = ("all", "not-recovered")


def run_config(config: dict[str, Any], record: dict[str, str] | None = None) -> dict[str, Any]:
    """Fly one configuration (runs in a worker process or on a Dask worker).

    Args:
        config: a :attr:`Configuration.config`.
        record: optionally ``{"dir": DIR, "when": "all" | "not-recovered"}``: save the flight
            as the rerun recording ``DIR/KEY.rrd`` (KEY = :func:`config_key`, the row's key),
            for every flown rollout or only for those that did not recover. DIR is a path on
            the worker's machine.

    Returns ``{"status": "ok"|"diverged"|"error", "error": message or None, "summary":
    summarise() dict or None}``, plus ``"recording"`` (the path written) or
    ``"recording_error"`` (one line) when a recording was asked for. A rollout that raises (``sys.exit`` in a plugin included) is
    an ``error`` outcome, not an exception (a plugin's failure: its one line, naming the plugin,
    the method and the time); a recording that cannot be written leaves the row
    as flown.
    """
    try:
        rollout, on_step = _prepare(config)
        result = rollout.run(on_step=on_step)
    except (Exception, SystemExit) as exc:  # noqa: BLE001 - any failure of one rollout is recorded, not raised
        return _error(exc)
    return _outcome(config, rollout, result, record)


def run_configs(configs: list[dict[str, Any]], record: dict[str, str] | None = None) -> list[dict[str, Any]]:
    """Fly several configurations together (:func:`quadsim.batch.fly`) and return their
    outcomes in order, each what :func:`run_config` returns for it: the flights are the same
    bytes batched or alone, so the rows are too (but ``wall_time``, each row's share of the
    batch's). A configuration that cannot be built is its own ``error`` outcome; if the batch
    raises while flying (a plugin's exception), each flight is flown again alone, so that
    the failure is the row of the flight that raised it."""
    from quadsim.batch import fly

    outcomes: list[dict[str, Any] | None] = [None] * len(configs)
    prepared = []
    for i, config in enumerate(configs):
        try:
            prepared.append((i, *_prepare(config)))
        except (Exception, SystemExit) as exc:  # noqa: BLE001 - recorded, as run_config does
            outcomes[i] = _error(exc)
    try:
        results = fly([r for _, r, _ in prepared], [o for _, _, o in prepared])
    except (Exception, SystemExit):  # noqa: BLE001 - which flight raised: each flown alone
        for i, _, _ in prepared:
            outcomes[i] = run_config(configs[i], record)
        return outcomes  # type: ignore[return-value]
    for (i, rollout, _), result in zip(prepared, results, strict=True):
        try:
            outcomes[i] = _outcome(configs[i], rollout, result, record)
        except (Exception, SystemExit) as exc:  # noqa: BLE001
            outcomes[i] = _error(exc)
    return outcomes  # type: ignore[return-value]


def _prepare(config: dict[str, Any]) -> tuple[Any, Callable[..., None] | None]:
    """The configuration's rollout and its wind observer (or None)."""
    from quadsim.loop.rollout import Rollout

    rollout = Rollout(scenario_from_dict(config["scenario"], source="campaign configuration"))
    on_step = _wind_switch(rollout, config["wind"]) if config.get("wind") else None
    return rollout, on_step


def _error(exc: BaseException) -> dict[str, Any]:
    """The ``error`` outcome of a rollout that raised."""
    from quadsim.loop.usercode import UserCodeError

    # A plugin's failure is its one line as it is (it names the plugin, method and time).
    message = exc.line if isinstance(exc, UserCodeError) else f"{type(exc).__name__}: {one_line(exc)}"
    return {"status": "error", "error": message, "summary": None}


def _outcome(config: dict[str, Any], rollout: Any, result: Any, record: dict[str, str] | None) -> dict[str, Any]:
    """The outcome of a flown rollout: its summary, and its recording if one was asked for."""
    try:
        from quadsim.analysis.metrics import flight_summary

        summary = flight_summary(rollout, result)  # as `quadsim run --json` gives it
    except (Exception, SystemExit) as exc:  # noqa: BLE001 - as a failure of the rollout
        return _error(exc)
    status = "diverged" if summary["diverged"] else "ok"
    outcome: dict[str, Any] = {"status": status, "error": None, "summary": summary}
    if record is not None and (record["when"] == "all" or not recovered(summary)):
        try:
            from quadsim.viz.log import save_rrd

            outcome["recording"] = str(save_rrd(result, rollout.vehicle,
                                                Path(record["dir"]) / f"{config_key(config)}.rrd"))
        except Exception as exc:  # noqa: BLE001 - the flight is still a result
            outcome["recording_error"] = f"{type(exc).__name__}: {one_line(exc)}"
    return outcome


def _wind_switch(rollout: Any, wind: dict[str, Any]) -> Callable[..., None]:
    """Set the air density on the rollout's own model and an ``on_step`` observer that turns
    the wind on at the first control step at or after ``start`` and off at or after ``end``."""
    import numpy as np

    from quadsim.frames import T_FLIP

    opt = rollout.vehicle.model.opt
    opt.density = wind["density"]
    wind_zup = T_FLIP @ np.asarray(wind["velocity"], dtype=float)  # NED -> MuJoCo z-up world
    start, end, dt = wind["start"], wind["end"], rollout.dt

    def blowing(t: float) -> bool:
        return t >= start and (end is None or t < end)

    opt.wind[:] = wind_zup if blowing(0.0) else 0.0

    def on_step(k: int, t: float, *_: Any) -> None:
        t_next = (k + 1) * dt  # the time of the next control step, as the loop computes it
        opt.wind[:] = wind_zup if blowing(t_next) else 0.0

    return on_step
