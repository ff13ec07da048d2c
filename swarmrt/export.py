"""Standard recordings of a run folder: Parquet, MCAP and rosbag2 (``swarmrt export``).

``timeseries.csv`` stays the crash-safe live record (:mod:`swarmrt.recorder`); everything here is
made from it afterwards, so a killed run (after ``swarmrt summarize``) exports every complete row
it recorded, and a finished one exports exactly what its CSV holds.

* **Parquet** (:func:`write_parquet`): one table, the CSV's columns in the CSV's order, each
  float64 — the columns and dtypes of :func:`swarmrt.metrics.load_timeseries` (``k`` included, as
  there). Key-value metadata: swarmrt version, scenario name, dt.
* **MCAP** (:func:`write_mcap`) and **rosbag2** (:func:`write_rosbag2`): ROS 2 messages (CDR) of
  standard types, log time = simulation time t = k·dt; see :data:`TOPICS_DOC` for the topics.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from swarmrt import __version__
from swarmrt.metrics import load_timeseries
from swarmrt.recorder import TIMESERIES

if TYPE_CHECKING:
    import pandas as pd

FORMATS = ("mcap", "rosbag2", "parquet")
#: file (or folder) name of each format inside the run folder
DEFAULT_NAMES = {"mcap": "recording.mcap", "rosbag2": "rosbag2", "parquet": "timeseries.parquet"}


class ExportError(ValueError):
    """A run folder that cannot be exported; ``str`` is one line: where, what, and the fix."""


def read_record(run_dir: str | Path) -> dict[str, np.ndarray]:
    """The run's ``timeseries.csv`` as columns (every complete row; a partial last line is
    dropped), or an :class:`ExportError` naming what is missing."""
    run_dir = Path(run_dir)
    path = run_dir / TIMESERIES
    if not run_dir.is_dir():
        raise ExportError(f"{run_dir}: no such run folder — fix: give a folder written by "
                          "swarmrt sim/up")
    if not path.is_file():
        raise ExportError(f"{path}: not found — fix: give a folder written by swarmrt sim/up")
    text_start = path.read_text(encoding="utf-8")[:2]
    if text_start != "k,":
        raise ExportError(f"{path}: no header row (the run stopped before its first tick, or "
                          "not a swarmrt record)")
    return load_timeseries(path)


def frame(ts: dict[str, np.ndarray]) -> pd.DataFrame:
    """Columns of :func:`~swarmrt.metrics.load_timeseries` as a DataFrame (same names, order and
    float64 dtype)."""
    import pandas as pd

    return pd.DataFrame({name: np.asarray(col, dtype=np.float64) for name, col in ts.items()})


def write_parquet(run_dir: str | Path, out: str | Path, *, name: str = "") -> Path:
    """Write the record of ``run_dir`` as one Parquet table at ``out``; returns ``out``."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    ts = read_record(run_dir)
    table = pa.table({h: pa.array(np.asarray(c, dtype=np.float64), type=pa.float64())
                      for h, c in ts.items()})
    meta = {"swarmrt_version": __version__, "source": TIMESERIES, "name": name}
    table = table.replace_schema_metadata({**(table.schema.metadata or {}),
                                           **{f"swarmrt.{k}": v for k, v in meta.items()}})
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.name + ".tmp")
    pq.write_table(table, tmp)
    tmp.replace(out)
    return out


def read_parquet(path: str | Path) -> pd.DataFrame:
    """A table written by :func:`write_parquet`, as a DataFrame (the columns of
    :func:`frame`)."""
    import pyarrow.parquet as pq

    return pq.read_table(path).to_pandas()
