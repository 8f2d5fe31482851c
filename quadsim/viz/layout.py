"""The layout (rerun blueprint) a recording or a live stream opens on."""

from __future__ import annotations

from collections.abc import Sequence

import rerun as rr
import rerun.blueprint as rrb

from quadsim.viz.rollout import POSITION_SERIES, ROTOR_SERIES, STATE_SERIES


def _panel(entity: str, name: str, visible: Sequence[bool] | None = None) -> rrb.TimeSeriesView:
    """A time-series panel on ``entity``, showing only the series where ``visible`` is True
    (all of them when None); hidden series stay in the legend."""
    overrides = None if visible is None else {entity: rr.SeriesLines(visible_series=list(visible))}
    return rrb.TimeSeriesView(origin=entity, name=name, overrides=overrides)


def _only(total: int, start: int, stop: int) -> list[bool]:
    return [start <= j < stop for j in range(total)]


def blueprint(signal_sizes: dict[str, int] | None = None, multiple_model: bool = True,
              motor: bool = False, wind: bool = False) -> rrb.Blueprint:
    """The layout a recording opens on: the 3D view and the event log on the left; tracking
    (Z first: the manoeuvre is a climb), attitude (and body velocity and rates), rotors (commands,
    commanded and actual thrust, motor state) and the active model on the right.

    Args:
        signal_sizes: controller signal name -> number of series, each given a tab; None
            (not yet known, as when streaming live) gives one tab for all of ``plots/signals``.
        multiple_model: include the active-model and J_i tabs (opened first).
        motor: include the motor-state tab (``plots/motor``).
        wind: include the wind tab (``plots/wind``) beside the position's.
    """
    npos = len(POSITION_SERIES)
    position = rrb.Tabs(
        _panel("/plots/position", "Z (down) vs reference", _only(npos, 4, 6)),
        _panel("/plots/position", "X (north) vs reference", _only(npos, 0, 2)),
        _panel("/plots/position", "Y (east) vs reference", _only(npos, 2, 4)),
        _panel("/plots/position", "position error", _only(npos, 6, 7)),
        *([_panel("/plots/wind", "wind (NED)")] if wind else []),
    )
    nrot, nstate = len(ROTOR_SERIES), len(STATE_SERIES)
    rotors = rrb.Tabs(
        _panel("/plots/rotors", "rotor commands", _only(nrot, 0, 4)),
        _panel("/plots/rotors", "rotor thrust: commanded and actual", _only(nrot, 4, 12)),
        _panel("/plots/rotors", "rotor thrust", _only(nrot, 8, 12)),
        *([_panel("/plots/motor", "motor state")] if motor else []),
    )
    attitude = rrb.Tabs(
        _panel("/plots/state", "attitude (ZYX Euler)", _only(nstate, 0, 3)),
        _panel("/plots/state", "body velocity (FRD)", _only(nstate, 3, 6)),
        _panel("/plots/state", "body rates (FRD)", _only(nstate, 9, 12)),
    )
    tabs = []
    if multiple_model:
        tabs.append(_panel("/plots/active_model", "active model"))
        tabs.append(_panel("/plots/costs", "switching costs J_i"))
    if signal_sizes is None:
        tabs.append(_panel("/plots/signals", "controller signals"))
    else:
        total, start = sum(signal_sizes.values()), 0
        for name, size in signal_sizes.items():
            tabs.append(_panel("/plots/signals", name, _only(total, start, start + size)))
            start += size
    right = [position, attitude, rotors]
    if tabs:
        right.append(rrb.Tabs(*tabs))
    left = rrb.Vertical(
        rrb.Spatial3DView(origin="/world", name="3D (z-up: x north, y west)"),
        rrb.TextLogView(origin="/events", name="events"),
        row_shares=[5, 1],
    )
    layout = rrb.Horizontal(left, rrb.Vertical(*right), column_shares=[3, 2])
    return rrb.Blueprint(layout, collapse_panels=True)


