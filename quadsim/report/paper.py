"""``quadsim paper``: Section 5 of the paper reproduced on the MuJoCo plant, and extended.

Runs, all 30 s with the climb of 1 m and faults at 13 s (bidirectional rotors unless said):

- the paper's two scenarios, (a) ``loe:rotor=1,factor=0.5@13`` and (b)
  ``invert:rotor=1,factor=0.5@13``, for l1, mrac, mm-l1 and mm-mrac (Figs. 4-12);
- beyond the paper: (b) on every rotor k = 2..4 for l1, mrac and mm-l1; the fault-free flight of
  mm-l1 for 60 s (it must never switch); (b) with unidirectional motors, where no hover exists;
  and (X-pro only) the inversion mid-turn on a circle and a figure-eight
  (:mod:`quadsim.report.manoeuvre`, its own section of REPORT.md).

and writes into ``--out`` (default ``paper_out/``): PNG figures analogous to Figs. 4-12,
``summary.json`` (metrics of every run) and ``REPORT.md`` (each claim of the paper beside the
numbers measured in *this* invocation, marked reproduced or not). Nothing is read from stored
values. Runs go to a process pool (``--workers``, default 2).

``--model PATH`` flies the same runs on another vehicle (e.g. ``assets/crazyflie2/scene.xml``),
with designs derived from its own MJCF and its motors as its file says. With one-way motors the
inversion cannot be recovered (no hover exists, :mod:`quadsim.analysis.feasibility`): the report says so
and shows the hover LP's verdict. ``--rotor-direction bidirectional|unidirectional`` flies every
run (but the one that is unidirectional on purpose) with those command limits instead of the
file's, as ``quadsim run --rotor-direction`` does, so the recovery claims can be tested with
reversible motors on a vehicle whose file is one-way; ``summary.json``'s ``settings`` and
REPORT.md record it. The envelope (X-pro only) is flown with the file's motors, so it is
skipped when the flag changes them.

This module holds :func:`reproduce` and the handling of the ``--out`` directory (the command's
flags and printing are :mod:`quadsim.cli.paper`); the runs are defined in :mod:`quadsim.report.paper_runs` and the claims, figures
and report text are made in :mod:`quadsim.report.paper_report` (issue #13: no file over about 500
lines). Their names are importable from here too.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import shutil
import stat
import tempfile
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from quadsim.errors import ConfigError
from quadsim.outputs import writable_dir
from quadsim.report.paper_report import (  # noqa: F401  (the claims, figures and report, importable from here)
    FINAL_ERROR_RECOVERED,
    LOST_ERROR,
    MAX_ERROR_RECOVERED,
    SWITCH_DEADLINE,
    _fmt_run,
    _lost,
    _m,
    _recovered,
    _switched_to,
    _vehicle_facts,
    _worst,
    evaluate_claims,
    evaluate_sweep,
    render_report,
    sweep_table,
    vehicle_claims,
    write_figures,
    write_sweep_figure,
)
from quadsim.report.paper_runs import (  # noqa: F401  (the runs, importable from here)
    FAULT_KINDS,
    INVERSION,
    LOSS,
    ONSET,
    SWEEP_CONTROLLERS,
    SWEEP_DURATION,
    SWEEP_FACTORS,
    SWEEP_ONSETS,
    TORQUE_MODEL_SET,
    Run,
    _fly,
    _summary_only,
    _sweep_runs,
    paper_runs,
    sweep_runs,
)


#: The list of files ``quadsim paper`` wrote into its --out directory (relative paths): only
#: these it may replace or remove there on a later run.
MANIFEST = ".quadsim-paper.json"
#: What ``quadsim paper`` writes into --out: REPORT.md, summary.json, its figures (``NAME.png``,
#: NAME lower-case letters, digits and underscores) and, with --save-rrd, ``recordings/KEY.rrd``.
#: A manifest entry naming anything else is not trusted (see :func:`_trusted`).
PAPER_FILES = frozenset({"REPORT.md", "summary.json"})
_FIGURE = re.compile(r"[a-z0-9_]+\.png")
RECORDINGS = "recordings"
_RECORDING = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.+-]*\.rrd")


class ManifestWarning(UserWarning):
    """A manifest in --out lists entries quadsim did not write there; they are left alone."""


def paper_output(rel: str) -> bool:
    """Whether ``rel`` (a path relative to --out) is a name ``quadsim paper`` writes."""
    if rel in PAPER_FILES or _FIGURE.fullmatch(rel):
        return True
    head, _, name = rel.partition("/")
    return head == RECORDINGS and "/" not in name and _RECORDING.fullmatch(name) is not None


def _inside(out: Path, rel: str) -> bool:
    """``out / rel`` lies in ``out`` with no symlink on the way (every parent a real directory)."""
    parts = rel.split("/")
    if rel.startswith("/") or "\0" in rel or any(p in ("", ".", "..") for p in parts):
        return False
    try:
        d = out
        for part in parts[:-1]:
            d = d / part
            if d.is_symlink() or (d.exists() and not d.is_dir()):
                return False
        return os.path.realpath(out / rel).startswith(os.path.realpath(out) + os.sep)
    except OSError:  # a name too long for the file system, say: not one quadsim wrote
        return False


def _trusted(out: Path, rel: object, kind: str) -> bool | None:
    """True: an entry of the manifest quadsim may replace or remove (a name it writes, inside
    ``out``, a regular file or a real directory, never a symlink). None: such a name, but
    nothing is there (nothing to remove, nothing to warn about). False otherwise."""
    if not isinstance(rel, str) or not _inside(out, rel):
        return False
    if not (paper_output(rel) if kind == "file" else rel == RECORDINGS):
        return False
    try:
        mode = (out / rel).lstat().st_mode
    except FileNotFoundError:
        return None
    except OSError:
        return False
    return stat.S_ISREG(mode) if kind == "file" else stat.S_ISDIR(mode)


def _shown(entry: str) -> str:
    """A manifest entry as a warning shows it: printable, at most about 60 characters."""
    text = entry if entry and entry.isprintable() else repr(entry)
    return text if len(text) <= 60 else text[:57] + "..."


def _read_manifest(out: Path) -> tuple[set[str], set[str], list[str]]:
    """(files, directories) quadsim wrote into ``out`` by an earlier run, from its manifest, and
    the entries of it that are not trusted (:func:`_trusted`): listed, but left alone."""
    path = out / MANIFEST
    if not path.exists():
        return set(), set(), []
    try:
        if path.is_symlink() or not path.is_file():
            raise ValueError("not a file")
        data = json.loads(path.read_text())
        files, dirs = data["files"], data.get("dirs", [])
        if not (isinstance(files, list) and isinstance(dirs, list)
                and all(isinstance(f, str) for f in files + dirs)):
            raise ValueError("not lists of names")
    except (OSError, ValueError, KeyError, TypeError, UnicodeDecodeError):
        raise ConfigError(f"--out {out}: {MANIFEST} is not the list of files quadsim wrote; "
                          "give an empty or new directory") from None
    verdicts = ([(f, "file", _trusted(out, f, "file")) for f in files]
                + [(d, "dir", _trusted(out, d, "dir")) for d in dirs])
    trusted_files = {f for f, kind, ok in verdicts if ok and kind == "file"}
    trusted_dirs = {d for d, kind, ok in verdicts if ok is not False and kind == "dir"}
    untrusted = list(dict.fromkeys(f for f, _, ok in verdicts if ok is False))
    return trusted_files, trusted_dirs, untrusted


def _files_in(d: Path) -> list[str]:
    """Every file (and symlink) under ``d``, as paths relative to it, sorted."""
    out = []
    for root, dirnames, names in os.walk(d):
        rel = Path(root).relative_to(d)
        out += [str(rel / n) if str(rel) != "." else n for n in names]
        out += [str(rel / n) if str(rel) != "." else n for n in dirnames if (Path(root) / n).is_symlink()]
    return sorted(out)


def check_out_dir(out: Path) -> tuple[set[str], set[str]]:
    """Before any flight: ``out`` is a new or empty directory, or holds only what an earlier
    ``quadsim paper`` wrote (its manifest's files), and can be written. Returns the earlier
    run's (files, directories). ConfigError otherwise: quadsim never deletes a user's files."""
    if out.exists() and not out.is_dir():
        raise ConfigError(f"--out {out} exists and is not a directory")
    existing = out
    while not existing.exists():
        existing = existing.parent
    if not existing.is_dir() or not writable_dir(existing):
        raise ConfigError(f"--out {out}: directory {existing} is not writable")
    if not out.exists():
        return set(), set()
    files, dirs, untrusted = _read_manifest(out)
    foreign = [f for f in _files_in(out) if f != MANIFEST and f not in files]
    if foreign:
        more = f" and {len(foreign) - 1} more" if len(foreign) > 1 else ""
        listed = (f", listed in {MANIFEST} but not a file quadsim paper writes" if foreign[0] in untrusted
                  else "")
        raise ConfigError(f"--out {out} holds files quadsim did not write ({foreign[0]}{more}{listed}); "
                          "give an empty or new directory (quadsim never deletes or replaces a user's files)")
    if not writable_dir(out):
        raise ConfigError(f"--out {out}: the directory is not writable")
    if untrusted:
        n = len(untrusted)
        shown = ", ".join(map(_shown, untrusted[:3])) + (f" and {n - 3} more" if n > 3 else "")
        warnings.warn(f"--out {out}: {MANIFEST} lists {n} entr{'y' if n == 1 else 'ies'} quadsim paper did not "
                      f"write there ({shown}); left alone", ManifestWarning, stacklevel=2)
    return files, dirs


def _write_manifest(d: Path, files: set[str], dirs: set[str]) -> None:
    from quadsim.outputs import written_in_place

    payload = {"written_by": "quadsim paper", "files": sorted(files), "dirs": sorted(dirs)}
    with written_in_place(d / MANIFEST) as tmp:
        tmp.write_text(json.dumps(payload, indent=1) + "\n")


def place_outputs(tmp: Path, out: Path, previous: tuple[set[str], set[str]]) -> None:
    """Move the files written in ``tmp`` (a fresh directory beside ``out``) into ``out``.

    A new ``out`` is ``tmp`` renamed. Into an existing one only quadsim's files move: the
    manifest is first widened to the old and new files, each new file replaces its namesake
    (an earlier run's), the earlier run's files this run did not write are removed, then the
    manifest lists this run's files. A file that appeared in ``out`` during the run and is not
    quadsim's is never touched: ConfigError, with the results left in ``tmp``."""
    new_files = [f for f in _files_in(tmp) if f != MANIFEST]
    unknown = [f for f in new_files if not paper_output(f)]
    if unknown:  # quadsim's own mistake: a later run would not trust the manifest's entry
        raise RuntimeError(f"quadsim paper wrote {unknown[0]}, a name paper.paper_output does not allow")
    new_dirs = {str(Path(f).parent) for f in new_files if str(Path(f).parent) != "."}
    if not out.exists():
        _write_manifest(tmp, set(new_files), new_dirs)
        tmp.rename(out)
        return
    old_files, old_dirs = previous
    now_files, now_dirs, _ = _read_manifest(out)  # its untrusted entries were named by check_out_dir
    old_files, old_dirs = old_files | now_files, old_dirs | now_dirs
    for f in new_files:
        target = out / f
        if (target.exists() or target.is_symlink()) and f not in old_files:
            raise ConfigError(f"--out {out}: {f} appeared there during the run and is not quadsim's; "
                              f"nothing was replaced, the results are in {tmp}")
    _write_manifest(out, old_files | set(new_files), old_dirs | new_dirs)
    for f in new_files:
        (out / f).parent.mkdir(parents=True, exist_ok=True)
        os.replace(tmp / f, out / f)
    for f in sorted(old_files - set(new_files)):
        if _trusted(out, f, "file"):  # still a regular file quadsim wrote, inside out: never a link
            (out / f).unlink()
    for d in sorted(old_dirs - new_dirs, key=len, reverse=True):
        if _trusted(out, d, "dir"):
            with contextlib.suppress(OSError):  # only if empty: never a file of the user's
                (out / d).rmdir()
    _write_manifest(out, set(new_files), new_dirs)
    shutil.rmtree(tmp)  # the fresh directory made for this run, now empty of results


@contextlib.contextmanager
def _stopped_on_interrupt(pool, stop):
    """Ctrl-C: the pool's workers ignore SIGINT (see quadsim.campaign.local_pool), so end them
    now rather than wait for their 30 s flights; nothing has been written yet."""
    try:
        yield
    except KeyboardInterrupt:
        stop(pool)
        raise


@dataclass
class PaperOutcome:
    """What :func:`reproduce` did: the claims (each with ``reproduced``), the seconds the paper's
    runs took, and the envelope's flights and seconds."""

    claims: list[dict]
    elapsed: float
    envelope_flights: int
    envelope_wall_time: float
    manoeuvre_flights: int = 0  # the faults mid-manoeuvre (quadsim.report.manoeuvre; X-pro only)
    manoeuvre_wall_time: float = 0.0


def with_rotor_direction(runs: list[Run], rotor_direction: str | None) -> list[Run]:
    """``runs`` with every scenario that flies the file's command limits (``rotor_direction``
    None) flown with ``rotor_direction`` instead; a run that sets its own (the unidirectional
    inversion) keeps it. None: the runs as they are."""
    if rotor_direction is None:
        return runs
    from dataclasses import replace

    return [r if r.scenario.rotor_direction is not None else Run(r.key, replace(r.scenario, rotor_direction=rotor_direction))
            for r in runs]


def rotor_direction_settings(model: str | None, rotor_direction: str | None) -> dict:
    """summary.json's ``settings``: the vehicle file (None: the X-pro), the ``--rotor-direction``
    asked for (None: as the file says), the file's own and the one flown (every run but
    ``b-unidirectional/mm-l1``, which is always unidirectional)."""
    from quadsim.scenario import ROTOR_DIRECTIONS
    from quadsim.vehicle.model import load_vehicle

    if rotor_direction is not None and rotor_direction not in ROTOR_DIRECTIONS:
        raise ConfigError(f"unknown rotor direction {rotor_direction!r}; choose one of {', '.join(ROTOR_DIRECTIONS)}")
    file_direction = load_vehicle(model).file_rotor_direction
    return {"model": None if model is None else str(model), "rotor_direction": rotor_direction,
            "file_rotor_direction": file_direction, "rotor_direction_flown": rotor_direction or file_direction}


def with_reference(runs: list[Run], reference: tuple[str, tuple] | None, plugins: tuple[str, ...] = ()) -> list[Run]:
    """``runs`` with every scenario flying ``reference`` ((kind, sorted (key, value) pairs), as
    :func:`quadsim.references.parse_reference` gives) instead of the paper's climb, with the
    ``plugins`` (absolute paths) a plugin kind needs in the pool's workers; None: the runs as
    they are."""
    if reference is None:
        return runs
    from dataclasses import replace

    kind, params = reference
    return [Run(r.key, replace(r.scenario, reference=kind, reference_params=params,
                               plugins=tuple(dict.fromkeys(r.scenario.plugins + tuple(plugins)))))
            for r in runs]


def reference_settings(spec: str | None, model: str | None, rotor_direction: str | None,
                       plugins: tuple[str, ...] = ()) -> tuple[tuple[str, tuple] | None, dict]:
    """``--reference``'s (kind, params) for :func:`with_reference` and summary.json's
    ``settings`` keys for it, checked before any flight: the kind and keys
    (:func:`quadsim.references.make`), and that the vehicle can fly it over the longest run
    (60 s, :mod:`quadsim.references.reach`); one ConfigError line otherwise. None or the
    paper's climb (``--reference climb``): (None, {}), today's runs and output."""
    if spec is None:
        return None, {}
    from quadsim.loop.rollout import Rollout
    from quadsim.references import parse_reference
    from quadsim.scenario import Scenario

    if not isinstance(spec, str):
        raise ConfigError(f"--reference must be a reference spec KIND[:key=value,...], got {spec!r}")
    kind, params = parse_reference(spec)
    longest = max(r.scenario.duration for r in paper_runs(model=model))
    sc = Scenario(controller="lqr", duration=longest, model=model, rotor_direction=rotor_direction,
                  reference=kind, reference_params=params, plugins=plugins)
    if sc.reference_is_default():
        return None, {}
    Rollout(sc)  # the reach check (and the vehicle's), as quadsim run makes it
    from quadsim.references.base import thaw

    return (kind, params), {"reference": {"spec": spec.strip(), "kind": kind,
                                          "params": {k: thaw(v) for k, v in params},
                                          **({"plugins": list(plugins)} if plugins else {})}}


def reproduce(out: Path, *, workers: int, save_rrd: bool = False, model: str | None = None,
              rotor_direction: str | None = None, reference: str | None = None, plugins: tuple[str, ...] = (),
              on_run: Callable[[str, dict], None] | None = None,
              on_warning: Callable[[str], None] | None = None,
              on_progress: Callable[[str, int, int], None] | None = None,
              robustness: bool = True) -> PaperOutcome:
    """Fly Section 5's runs, the sweep and the envelope on ``workers`` processes and write the
    figures, ``summary.json`` and ``REPORT.md`` into ``out`` (all of them or, on an error, none).

    ``out`` is checked before any flight (:func:`check_out_dir`: never a user's file, and
    writable); what it leaves alone is reported through ``on_warning(text)``. ``on_run(key,
    summary)`` is called as each of the paper's runs lands, and ``on_progress(stage, done,
    total)`` as each flight of a stage lands (``stage``: "runs", the paper's runs; "sweep", the
    sweep's flights not among them; "envelope"; first with ``done`` 0), for a progress display.
    ``model``: an MJCF file or a built-in vehicle's name (default the X-pro). ``rotor_direction``:
    "bidirectional" or "unidirectional" to fly the runs with those command limits instead of the
    file's (:func:`with_rotor_direction`; None, the default, as the file says). ``robustness``
    (default True): also the built-in designs' robustness scores on the quick grid
    (:mod:`quadsim.report.paper_robustness`; progress stage "robustness").
    ``reference``: a spec ``KIND[:key=value,...]`` the paper's runs and the sweep fly instead of
    the climb (:func:`reference_settings`; the claims are evaluated on it, and summary.json's
    ``settings`` and REPORT.md say so; the envelope and the manoeuvre section fly their own
    references and are not flown); None or ``climb``: today's runs and output. ``plugins``:
    plugin files loaded first (a plugin's reference kind), flown with the reference's runs."""
    from quadsim.campaign import check_workers
    from quadsim.plugins import load_plugins, resolve_paths

    check_workers(workers)
    plugins = tuple(resolve_paths(plugins, None))
    load_plugins(plugins)
    settings = rotor_direction_settings(model, rotor_direction)
    flown_reference, reference_keys = reference_settings(reference, model, rotor_direction, plugins)
    settings.update(reference_keys)
    out = Path(out)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", ManifestWarning)
        previous = check_out_dir(out)  # before any flight: never a user's files, and writable
    for w in caught:
        if issubclass(w.category, ManifestWarning):
            if on_warning is not None:
                on_warning(str(w.message))
        else:
            warnings.showwarning(w.message, w.category, w.filename, w.lineno)
    started = time.perf_counter()
    vehicle_facts = _vehicle_facts(model)
    if vehicle_facts is not None and rotor_direction is not None:
        vehicle_facts = {**vehicle_facts, "rotor_direction_flown": settings["rotor_direction_flown"]}
    runs = with_reference(with_rotor_direction(paper_runs(model=model), rotor_direction), flown_reference, plugins)
    results = {}
    summaries = {}
    from quadsim.campaign import local_pool, stop_pool

    def progress(stage: str, done: int, total: int) -> None:
        if on_progress is not None:
            on_progress(stage, done, total)

    with local_pool(workers) as pool, _stopped_on_interrupt(pool, stop_pool):
        progress("runs", 0, len(runs))
        for i, (key, summary, result) in enumerate(pool.map(_fly, runs), 1):
            summaries[key] = summary
            results[key] = result
            if on_run is not None:
                on_run(key, summary)
            progress("runs", i, len(runs))
        # A sweep flight identical to a paper run (the 30 s loss and inversion of the fault
        # kinds) is not flown again.
        flown = {run.scenario: summaries[run.key] for run in runs}
        extra = with_reference(with_rotor_direction(sweep_runs(model), rotor_direction), flown_reference, plugins)
        todo = [r for r in extra if r.scenario not in flown]
        new = {}
        progress("sweep", 0, len(todo))
        for i, (key, summary) in enumerate(pool.map(_summary_only, todo, chunksize=4), 1):
            new[key] = summary
            progress("sweep", i, len(todo))
        sweep = {r.key: flown[r.scenario] if r.scenario in flown else new[r.key] for r in extra}
        paper_done = time.perf_counter()
        from quadsim.report import envelope  # robustness to motor lag and delay, and beyond the paper

        if flown_reference is not None:
            env = envelope.EnvelopeResults(skipped=f"the envelope flies its own flights (the paper's climb and its "
                                                   f"circles); it was not flown for --reference "
                                                   f"{settings['reference']['spec']}")
        elif model is None and settings["rotor_direction_flown"] != settings["file_rotor_direction"]:
            env = envelope.EnvelopeResults(skipped=f"the envelope is flown with the X-pro's motors as its file has them "
                                                   f"({settings['file_rotor_direction']}); it was not flown for "
                                                   f"--rotor-direction {rotor_direction}")
        else:
            env = envelope.fly(pool, model, on_progress=lambda done, total: progress("envelope", done, total))
        # Faults mid-manoeuvre (quadsim.report.manoeuvre): the X-pro's designs on moving references.
        moves = None
        if model is None and flown_reference is None:  # its own paths: not flown for --reference
            from quadsim.report import manoeuvre

            moves = manoeuvre.fly(pool, _summary_only,
                                  on_progress=lambda done, total: progress("manoeuvre", done, total))
    elapsed = paper_done - started
    from quadsim.report import paper_robustness

    robust = paper_robustness.fly(workers, model, on_progress=on_progress) if robustness else None
    # Write everything into a temporary directory, then move it in place: no half-written output.
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=".paper-", dir=out.parent))
    try:
        figures = write_figures(results, tmp)
        figures.update(write_sweep_figure(sweep, tmp))
        env_figures = envelope.write_figure(env, tmp)
        unit = (vehicle_facts or {}).get("command_unit", "V^2")  # V^2: the X-pro's, and a stubbed vehicle's
        claims = (evaluate_claims(summaries, unit) + evaluate_sweep(sweep)
                  + vehicle_claims(summaries, vehicle_facts))
        move_claims = manoeuvre.claims(moves) if moves is not None else []
        claims += move_claims
        if flown_reference is not None:  # each claim labelled with the reference it was evaluated on
            claims = [{**c, "reference": settings["reference"]["spec"]} for c in claims]
        if save_rrd:
            from quadsim.viz.log import save_rrd as save
            from quadsim.vehicle.model import load_vehicle

            (tmp / "recordings").mkdir()
            for key, res in results.items():
                vehicle = load_vehicle(res.scenario.model, res.scenario.rotor_direction)
                save(res, vehicle, tmp / "recordings" / (key.replace("/", "_") + ".rrd"))
        payload = {"runs": summaries, "sweep": sweep, "claims": claims, "elapsed_s": elapsed,
                   **envelope.summary_keys(env), **paper_robustness.summary_keys(robust),
                   **(manoeuvre.summary_keys(moves) if moves is not None else {}), "settings": settings}
        (tmp / "summary.json").write_text(json.dumps(payload, indent=2) + "\n")
        (tmp / "REPORT.md").write_text(render_report(summaries, claims, figures, elapsed, sweep, vehicle_facts,
                                                     settings)
                                       + envelope.render_section(env, env_figures, evaluate_claims(summaries))
                                       + (manoeuvre.render_section(moves, move_claims) if moves is not None
                                          else "")
                                       + paper_robustness.render_section(robust))
        place_outputs(tmp, out, previous)
    except ConfigError:
        raise  # the results stay in tmp, as the message says
    except BaseException:
        if tmp.exists():
            shutil.rmtree(tmp)  # the fresh directory made above: only this run's files
        raise
    return PaperOutcome(claims, elapsed, env.flights, env.wall_time,
                        moves.flights if moves is not None else 0,
                        moves.wall_time if moves is not None else 0.0)
