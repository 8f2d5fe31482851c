"""The hover LPs' cache (quadsim.analysis.lp, quadsim.cache.remember) gives back what HiGHS
returned, to the bit, for the same problem only; a damaged or unwritable cache only means that
HiGHS runs again."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from quadsim.analysis import lp
from quadsim.analysis.feasibility import hover_feasibility
from quadsim.vehicle.model import load_vehicle, read_params


@pytest.fixture
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("QUADSIM_CACHE_DIR", str(tmp_path))
    return tmp_path / "lp"


def _params(scale: float = 1.0):
    v = load_vehicle()
    p = read_params(v.model, v.body_id, v.actuator_ids, v.site_ids, v.rotor_direction)
    w = p.wrench.copy()
    w[:, 0] *= scale  # rotor 1's thrust and moments scaled: a loss (0 < scale < 1) or an inversion (< 0)
    return dataclasses.replace(p, wrench=w)


def _problem(p):
    """The hover LP of quadsim.analysis.feasibility, built the same way, as linprog's arguments."""
    w, n = p.wrench, p.wrench.shape[1]
    lo, hi = p.ctrl_range[:, 0], p.ctrl_range[:, 1]
    cost = np.r_[np.zeros(n), -1.0]
    a_ub = np.vstack([np.r_[np.eye(n)[i], 1.0] for i in range(n)] + [np.r_[-np.eye(n)[i], 1.0] for i in range(n)])
    b_ub = np.r_[hi, -lo]
    a_eq = np.hstack([w, np.zeros((6, 1))])
    b_eq = np.array([0.0, 0.0, -p.weight, 0.0, 0.0, 0.0])
    return cost, a_ub, b_ub, a_eq, b_eq, [(None, None)] * n + [(None, float(np.max(hi - lo)))]


def _same(a: lp.LPResult, b: lp.LPResult) -> bool:
    same_x = (a.x is None and b.x is None) or (a.x is not None and b.x is not None and a.x.tobytes() == b.x.tobytes())
    return a.status == b.status and np.array([a.fun]).tobytes() == np.array([b.fun]).tobytes() and same_x


@pytest.mark.parametrize("scale", [1.0, 0.5, -0.5])
def test_a_remembered_solution_is_highs_to_the_bit(cache, scale, monkeypatch):
    problem = _problem(_params(scale))  # loading the vehicle solves and remembers its own checks' LPs
    before = set(cache.glob("*.npz"))
    direct = lp.solve(*problem)
    first = lp.linprog(*problem)
    assert _same(first, direct)
    assert len(set(cache.glob("*.npz")) - before) == 1

    def no_highs(*args, **kwargs):
        raise AssertionError("HiGHS ran although the problem was solved before")

    monkeypatch.setattr(lp, "solve", no_highs)
    assert _same(lp.linprog(*problem), direct)


def test_an_inverted_rotor_on_one_way_motors_is_remembered_as_infeasible(cache):
    """Rotor 1 inverted with u >= 0: no hover (paper notes), and that verdict comes back too."""
    p = _params(-1.0)
    one_way = p.ctrl_range.copy()
    one_way[:, 0] = np.maximum(one_way[:, 0], 0.0)
    p = dataclasses.replace(p, ctrl_range=one_way)
    first, again = hover_feasibility(p), hover_feasibility(p)
    assert not first.feasible and not again.feasible
    assert first.margin == again.margin and (first.command is None) == (again.command is None)


def test_another_problem_is_not_read_from_an_entry(cache):
    a, b = _problem(_params(1.0)), _problem(_params(0.5))
    before = set(cache.glob("*.npz"))
    ra, rb = lp.linprog(*a), lp.linprog(*b)
    assert len(set(cache.glob("*.npz")) - before) == 2
    assert ra.fun != rb.fun  # a weaker rotor 1 leaves less margin
    assert _same(rb, lp.solve(*b))


def test_a_damaged_entry_is_solved_again(cache):
    problem = _problem(_params(0.5))
    before = set(cache.glob("*.npz"))
    want = lp.solve(*problem)
    lp.linprog(*problem)
    (entry,) = set(cache.glob("*.npz")) - before
    entry.write_bytes(entry.read_bytes()[:40])  # truncated, as by a killed writer on another file system
    assert _same(lp.linprog(*problem), want)
    assert _same(lp.linprog(*problem), want)  # and the rewritten entry reads


def test_an_unwritable_cache_only_means_highs_runs(tmp_path, monkeypatch):
    blocker = tmp_path / "not-a-directory"
    blocker.write_text("")
    monkeypatch.setenv("QUADSIM_CACHE_DIR", str(blocker))
    monkeypatch.setenv("XDG_CACHE_HOME", str(blocker))
    monkeypatch.setenv("TMPDIR", str(blocker))
    import tempfile

    monkeypatch.setattr(tempfile, "tempdir", str(blocker))
    problem = _problem(_params(1.0))
    assert _same(lp.linprog(*problem), lp.solve(*problem))


def test_an_entry_is_read_once_per_process_and_handed_out_as_copies(cache, monkeypatch):
    from quadsim import cache as qcache

    problem = _problem(_params(0.75))
    first = lp.linprog(*problem)
    for entry in cache.glob("*.npz"):
        entry.unlink()  # from now on only the process's memory has it

    def no_highs(*args, **kwargs):
        raise AssertionError("HiGHS ran although this process solved the problem before")

    monkeypatch.setattr(lp, "solve", no_highs)
    again = lp.linprog(*problem)
    assert _same(first, again)
    out = qcache.remember("memo-test", "n", "1", [np.arange(3.0)], lambda: [np.arange(3.0)])
    out[0][:] = -1.0  # a caller's edit stays the caller's
    assert np.array_equal(qcache.remember("memo-test", "n", "1", [np.arange(3.0)], lambda: [np.zeros(3)])[0],
                          np.arange(3.0))
