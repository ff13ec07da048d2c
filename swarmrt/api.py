"""The public Python API: ``swarmrt.load``, ``swarmrt.simulate``, ``swarmrt.up``.

The same scenario files, validation and one-line errors as the command line, and the same run
folder — or none::

    import swarmrt

    sc = swarmrt.load("topologies/triangle.toml", duration=5, estimator__gamma=5)
    res = swarmrt.simulate(sc, faults=["loss links=* rate=0.3"])
    res.summary["E_final"]        # summary.json, as `swarmrt sim` writes it
    res.timeseries["R1.x"]        # timeseries.csv as a pandas DataFrame (float64 columns)
    figs = res.figures()          # matplotlib Figures of `swarmrt report`, nothing written
    res.save("runs/mine")         # the run folder `swarmrt sim --out runs/mine` would leave

With ``out=None`` (the default) the run goes to a temporary folder that is read and deleted, so
nothing is left on disk; ``out=DIR`` keeps the folder, exactly as ``--out DIR``. Every mistake in
the input (a bad key, a bad value, a bad fault, a missing file) raises :class:`SwarmrtError`,
whose text is the line the command line prints after ``error:``.

Overrides are topology keys: ``section__key=value`` (``__`` stands for the dot of ``--set``,
``robots__R1__pose=[0, 0, 1]``), or a section as a mapping, ``estimator={"gamma": 5}``; values
are Python numbers, booleans, strings and lists. ``duration=`` is ``--duration``.

The time series is a pandas DataFrame rather than a polars one: pandas is what matplotlib,
seaborn, statsmodels and most notebooks take, and converting is one call either way
(``polars.from_pandas``).
"""

from __future__ import annotations

import json
import tempfile
import warnings
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from swarmrt.recorder import TIMESERIES
from swarmrt.run import RUN_INFO, SUMMARY, TOPOLOGY_COPY
from swarmrt.topology import Topology, TopologyError, load_topology

if TYPE_CHECKING:
    import pandas as pd
    from matplotlib.figure import Figure

__all__ = ["Result", "Scenario", "SwarmrtError", "load", "simulate", "up"]

#: the files of a run folder that make its record (`swarmrt report`/`summarize`/`export` read them)
RECORD_FILES = (TIMESERIES, SUMMARY, TOPOLOGY_COPY, RUN_INFO)

#: ``progress(k, ticks)`` of :func:`simulate`
Progress = Callable[[int, int], None]
#: ``progress(t, duration)`` of :func:`up` [simulation s]
UpProgress = Callable[[float, float], None]


class SwarmrtError(ValueError):
    """Bad input or a failed run; ``str`` is one line (where, what, fix), as the CLI prints it."""


@dataclass(frozen=True)
class Scenario:
    """A validated scenario: the topology file after its overrides, ready to run."""

    topology: Topology
    path: Path
    overrides: tuple[str, ...] = ()
    faults: tuple[str, ...] = ()

    @property
    def name(self) -> str:
        return self.topology.name

    @property
    def duration(self) -> float:
        """Simulated time [s]."""
        return self.topology.sim.duration

    @property
    def dt(self) -> float:
        """Tick [s]."""
        return self.topology.sim.dt

    @property
    def robot_ids(self) -> list[str]:
        return self.topology.robot_ids

    def with_faults(self, faults: str | Iterable[str]) -> Scenario:
        """This scenario with ``--fault`` strings added (validated; :class:`SwarmrtError`)."""
        extra = _strings(faults)
        if not extra:
            return self
        return _load(self.path, self.overrides, self.faults + extra)


def _toml_value(value: Any) -> str:
    """``value`` as the VALUE of ``--set KEY=VALUE`` (TOML, one line: ``[0, 0, 1]``)."""
    import tomli_w

    if isinstance(value, list | tuple):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    try:
        return tomli_w.dumps({"v": value}).partition("=")[2].strip()
    except TypeError:
        return str(value)  # not a TOML value: the validation names the key and what it got


def _assignments(prefix: str, value: Any) -> list[str]:
    if isinstance(value, Mapping):
        out: list[str] = []
        for k, v in value.items():
            out += _assignments(f"{prefix}.{k}", v)
        return out
    return [f"{prefix}={_toml_value(value)}"]


def override_strings(overrides: Mapping[str, Any], duration: float | None = None) -> list[str]:
    """Keyword overrides as the CLI's ``--set KEY=VALUE`` strings (``--duration`` last)."""
    out: list[str] = []
    for key, value in overrides.items():
        out += _assignments(key.replace("__", "."), value)
    if duration is not None:
        out.append(f"sim.duration={float(duration)!r}")
    return out


def _strings(items: str | Iterable[str]) -> tuple[str, ...]:
    """A ``--fault`` string or several (one string is one fault, not its characters)."""
    return (items,) if isinstance(items, str) else tuple(items)


def _load(path: Path, overrides: Iterable[str], faults: str | Iterable[str]) -> Scenario:
    from swarmrt.faults import fault_warnings

    ov, fl = tuple(overrides), _strings(faults)
    try:
        topo = load_topology(path, ov, fl, agents=True)
    except TopologyError as exc:
        raise SwarmrtError(str(exc)) from None
    for w in fault_warnings(topo):
        warnings.warn(w, stacklevel=3)
    return Scenario(topo, path, ov, fl)


def load(path: str | Path, *, duration: float | None = None, faults: str | Iterable[str] = (),
         **overrides: Any) -> Scenario:
    """Read and validate a scenario file, as ``swarmrt validate PATH --set … --fault …``.

    ``duration``: ``--duration`` [s]; ``faults``: ``--fault`` strings (``"loss links=* rate=0.3"``);
    ``overrides``: topology keys (``estimator__gamma=5`` or ``estimator={"gamma": 5}``).
    Raises :class:`SwarmrtError` with the CLI's one-line message.
    """
    return _load(Path(path), override_strings(overrides, duration), faults)


def _scenario(scenario: Scenario | str | Path, faults: str | Iterable[str]) -> Scenario:
    sc = scenario if isinstance(scenario, Scenario) else load(scenario)
    return sc.with_faults(faults)


@dataclass(frozen=True)
class Result:
    """A finished run: its summary, its time series, its figures; ``save`` writes its folder."""

    scenario: Scenario
    summary: dict[str, Any]
    #: ``timeseries.csv`` as a DataFrame: the CSV's columns, float64 (``load_timeseries``)
    timeseries: pd.DataFrame
    #: the run folder when ``out`` was given, else None (nothing was left on disk)
    run_dir: Path | None
    files: Mapping[str, bytes] = field(repr=False)

    def figures(self) -> dict[str, Figure]:
        """The figures of ``swarmrt report`` by name (``trajectories``, ``total_error``, …), as
        matplotlib Figures; nothing is written."""
        from swarmrt import report
        from swarmrt.metrics import run_metrics

        ts = {str(c): self.timeseries[c].to_numpy() for c in self.timeseries.columns}
        topo = self.scenario.topology
        run = report.RunData(self.run_dir or Path("."), self.summary, ts, topo,
                             run_metrics(ts, topo))
        figs: dict[str, Figure] = {}
        for name, _heading, make in report.FIGURES:
            fig = make(run)
            if fig is not None:
                figs[name] = fig
        return figs

    def export(self, path: str | Path, format: str = "mcap", distro: str = "jazzy") -> Path:
        """Write the run as ``swarmrt export --format FORMAT`` does (``mcap``, ``rosbag2``,
        ``parquet``) to ``path``; returns it. Raises :class:`SwarmrtError`."""
        from swarmrt.export import ExportError, RunRecord, export_record

        ts = {str(c): self.timeseries[c].to_numpy() for c in self.timeseries.columns}
        record = RunRecord(ts, self.scenario.topology, self.summary,
                           self.files[TOPOLOGY_COPY].decode("utf-8"))
        try:
            return export_record(record, format, path, distro)
        except ExportError as exc:
            raise SwarmrtError(str(exc)) from None

    def save(self, directory: str | Path) -> Path:
        """Write the run folder (``timeseries.csv``, ``summary.json``, ``topology.toml``,
        ``run.json``) into ``directory``, byte for byte the run's; returns its path."""
        out = Path(directory)
        if (out / TIMESERIES).exists():
            raise SwarmrtError(f"{out}: already holds a run ({TIMESERIES}) — fix: save into a "
                               "new folder")
        out.mkdir(parents=True, exist_ok=True)
        for name, data in self.files.items():
            (out / name).write_bytes(data)
        return out


def _result(scenario: Scenario, run_dir: Path, keep: bool) -> Result:
    from swarmrt.export import frame, read_record

    files = {n: (run_dir / n).read_bytes() for n in RECORD_FILES if (run_dir / n).is_file()}
    summary: dict[str, Any] = json.loads(files[SUMMARY])
    return Result(scenario, summary, frame(read_record(run_dir)), run_dir if keep else None,
                  files)


def simulate(scenario: Scenario | str | Path, out: str | Path | None = None, *,
             faults: str | Iterable[str] = (), progress: Progress | None = None) -> Result:
    """Run ``scenario`` in this process, as ``swarmrt sim``; ``out=None`` leaves nothing on disk.

    ``faults``: more ``--fault`` strings for this run. Raises :class:`SwarmrtError`.
    """
    from swarmrt.faults import PROCESS_KINDS
    from swarmrt.sim import run_sim

    sc = _scenario(scenario, faults)
    crash = [f for f in sc.topology.faults if f.kind in PROCESS_KINDS]
    if crash:  # the CLI's words
        raise SwarmrtError(f"{crash[0].kind} faults stop and restart robot processes; "
                           "run them with `swarmrt up`")

    def run(run_dir: Path) -> Result:
        run_sim(sc.topology, run_dir, topology_path=sc.path, progress=progress,
                base_dir=sc.path.parent)
        return _result(sc, run_dir, keep=out is not None)

    if out is not None:
        return run(Path(out))
    with tempfile.TemporaryDirectory(prefix="swarmrt-sim-") as tmp:
        return run(Path(tmp))


def up(scenario: Scenario | str | Path, out: str | Path | None = None, *,
       faults: str | Iterable[str] = (), clock: str = "lockstep", run_id: str | None = None,
       start_timeout: float = 30.0, progress: UpProgress | None = None) -> Result:
    """Run ``scenario`` as OS processes over Zenoh, as ``swarmrt up`` (a private router on a free
    loopback port); ``out=None`` leaves nothing on disk. Raises :class:`SwarmrtError` when the
    input is bad or the run fails (with ``out`` given, its folder and ``logs/`` stay)."""
    from swarmrt.keys import check_run_id
    from swarmrt.runtime.up import UpOptions, run_up

    sc = _scenario(scenario, faults)
    if clock not in ("lockstep", "realtime"):
        raise SwarmrtError(f"--clock {clock!r}: use lockstep or realtime")
    if run_id is not None:
        try:
            check_run_id(run_id)
        except ValueError as exc:
            raise SwarmrtError(str(exc)) from None
    opts = UpOptions(clock=clock, run_id=run_id, start_timeout=start_timeout,
                     overrides=sc.overrides, faults=sc.faults)

    def run(run_dir: Path) -> Result:
        res = run_up(sc.topology, sc.path, run_dir, opts, progress=progress)
        if res.error:
            raise SwarmrtError(res.error)
        return _result(sc, run_dir, keep=out is not None)

    if out is not None:
        return run(Path(out))
    with tempfile.TemporaryDirectory(prefix="swarmrt-up-") as tmp:
        return run(Path(tmp))
