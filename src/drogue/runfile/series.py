"""Angle series in run files: the ``drogue.DrogueAngles`` schema, a run's angles as an
:class:`~drogue.angles.AngleSeries`, and the interchange CSV (docs/conventions.md)."""

from __future__ import annotations

import os
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd

if TYPE_CHECKING:
    from drogue.angles import AngleSeries
from drogue.angles import AngleSeries
from drogue.atomic import write_atomic
from drogue.errors import DrogueError
from drogue.runfile.reader import Run, read_run

ANGLES_SCHEMA = "drogue.DrogueAngles"
#: The schema of the canopies' own state, ``/canopy/<chute>`` (``track --canopy``).
CANOPY_SCHEMA = "drogue.CanopyState"


def angles_schema(chutes: int) -> dict[str, Any]:
    """JSON Schema of a drogue angle series sample (``drogue.DrogueAngles``).

    Flat, so Foxglove's Plot panel plots every field: ``bet_s``, the effective
    ``pitch_deg``/``yaw_deg`` and per chute ``chuteN_pitch_deg``/``chuteN_yaw_deg``;
    other numeric fields (uncertainties, status codes) may follow.
    """
    props: dict[str, Any] = {
        "bet_s": {"type": "number", "description": "BET, seconds of day"},
        "pitch_deg": {"type": "number", "description": "effective drogue pitch atan2(d_z, d_x), deg"},
        "yaw_deg": {"type": "number", "description": "effective drogue yaw atan2(d_y, d_x), deg"},
    }
    for n in range(1, chutes + 1):
        props[f"chute{n}_pitch_deg"] = {"type": "number", "description": f"chute {n} pitch, deg"}
        props[f"chute{n}_yaw_deg"] = {"type": "number", "description": f"chute {n} yaw, deg"}
    return {"title": ANGLES_SCHEMA, "type": "object", "properties": props, "required": ["bet_s", "pitch_deg", "yaw_deg"]}


def angles_interchange_table(run: Run, topic: str) -> pd.DataFrame:
    """An angle-series topic in the interchange form of docs/conventions.md.

    Columns: ``time_s`` (BET seconds of day), ``pitch_deg``, ``yaw_deg``, then the
    per-chute and any other numeric columns of the messages.
    """
    table = run.frame(topic).drop(columns=["log_time_ns"])
    table = table.rename(columns={"bet_s": "time_s"})
    first = ["time_s", "pitch_deg", "yaw_deg"]
    rest = [c for c in table.columns if c not in first and pd.api.types.is_numeric_dtype(table[c])]
    return table[first + rest]


def topic_file_stem(topic: str) -> str:
    """A file name for a topic: ``/drogue/angles`` -> ``drogue_angles``."""
    stem = "".join(ch if ch.isalnum() or ch in "-_" else "_" for ch in topic.strip("/"))
    return stem or "topic"


def export_csv(run: Run, out_dir: str | os.PathLike) -> list[Path]:
    """Write every angle-series topic of a run as an interchange CSV in ``out_dir``, and every canopy-state topic
    (``/canopy/<chute>``) as its table, a row per frame (``canopy_<chute>.csv``).

    Returns the files written. Raises a :class:`DrogueError` if the run has no
    angle series.
    """
    topics = run.topics_with_schema(ANGLES_SCHEMA)
    if not topics:
        raise DrogueError(f"{run.path}: no angle series ({ANGLES_SCHEMA}) topic to export")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    for topic in topics:
        target = out_dir / f"{topic_file_stem(topic)}.csv"
        written.append(write_atomic(target, angles_interchange_table(run, topic).to_csv(index=False, float_format="%.6f")))
    for topic in run.topics_with_schema(CANOPY_SCHEMA):
        target = out_dir / f"{topic_file_stem(topic)}.csv"
        written.append(write_atomic(target, run.frame(topic).to_csv(index=False, float_format="%.6f")))
    return written


def read_angle_series(path: str | os.PathLike, topic: str | None = None, kind: str | None = None) -> AngleSeries:
    """Read drogue angles from an interchange CSV or a run file, as an :class:`~drogue.angles.AngleSeries`.

    CSV: a ``time_s`` column (BET seconds of day; ``bet_s`` as a synthetic film's truth names it), and the effective drogue's
    ``pitch_deg``, ``yaw_deg`` or per chute ``<chute>_pitch_deg``, ``<chute>_yaw_deg``
    (``chute1_pitch_deg``, ...) or both; blank cells are samples not measured (NaN).
    Run file: the ``drogue.DrogueAngles`` topic ``topic`` (default the first), or a
    Monte Carlo's ``/monte_carlo/bands``, whose median (``*_p50``) is the series.

    Samples not measured stay NaN (a lost vent, a gap): every consumer counts what it
    leaves out. :meth:`AngleSeries.check` refuses them where every sample is needed.

    Parameters
    ----------
    kind : str, optional
        What the series is (:data:`~drogue.angles.SERIES_KINDS`); by default from the
        run file (its ``tracking`` or ``simulation`` metadata, a truth or a Monte Carlo
        topic), ``table`` for a CSV.

    Raises
    ------
    DrogueError
        Naming the file and the missing column or topic, a time that is not a number,
        not increasing, or a cell that is not a number.
    """
    path = Path(path)
    if not path.is_file():
        raise DrogueError(f"{path}: angle series file not found")
    suffix = path.suffix.lower()
    if suffix == ".mcap":
        return run_angle_series(read_run(path), topic, kind)
    expected = "a run file (.mcap) or an interchange CSV (time_s or bet_s, pitch_deg, yaw_deg[, <chute>_pitch_deg, ...])"
    if suffix in (".yaml", ".yml", ".json", ".mov", ".mp4", ".avi", ".mkv"):
        what = {".yaml": "a YAML file", ".yml": "a YAML file", ".json": "a JSON file"}.get(suffix, "a film")
        raise DrogueError(f"{path}: {what}, not an angle series: expected {expected}")
    try:
        table = pd.read_csv(path, comment="#", skipinitialspace=True)
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as exc:
        reason = (
            "not text"
            if isinstance(exc, UnicodeDecodeError)
            else "no rows"
            if isinstance(exc, pd.errors.EmptyDataError)
            else "rows of unequal length"
        )
        raise DrogueError(f"{path}: not a CSV table ({reason}): expected {expected}") from None
    if "time_s" not in table.columns and "bet_s" in table.columns:  # a synthetic film's truth CSV names its time bet_s
        table = table.rename(columns={"bet_s": "time_s"})
    truth = path.name.endswith(".truth.csv")
    return _series_from_table(table, str(path), str(path), kind or ("truth" if truth else "table"), "")


def run_angle_series(run: Run, topic: str | None = None, kind: str | None = None) -> AngleSeries:
    """:func:`read_angle_series` of a run file already open."""
    table, found_kind, where = _run_angle_table(run, topic)
    partial = run.metadata.get("run_status", {}).get("reason", "") or "partial" if run.status == "partial" else ""
    return _series_from_table(table, where, str(run.path), kind or found_kind, partial)


def _series_from_table(table: pd.DataFrame, where: str, source: str, kind: str, partial: str) -> AngleSeries:
    """An angle table (a CSV's columns) as an AngleSeries; ``where`` names it in messages."""

    if "time_s" not in table.columns:
        raise DrogueError(f"{where}: column 'time_s' (BET seconds of day) is missing")
    # per-chute angle columns; a run's uncertainties (sigma_pitch_deg, chute1_sigma_pitch_deg) are not chutes
    chutes = [
        c[: -len("_pitch_deg")]
        for c in table.columns
        if c.endswith("_pitch_deg") and c != "pitch_deg" and not (c.startswith("sigma_") or c.endswith("_sigma_pitch_deg"))
    ]
    for chute in chutes:
        if f"{chute}_yaw_deg" not in table.columns:
            raise DrogueError(f"{where}: column '{chute}_yaw_deg' is missing")
    has_effective = "pitch_deg" in table.columns or "yaw_deg" in table.columns
    if has_effective and not {"pitch_deg", "yaw_deg"} <= set(table.columns):
        raise DrogueError(f"{where}: column '{'yaw_deg' if 'pitch_deg' in table.columns else 'pitch_deg'}' is missing")
    if not chutes and not has_effective:
        raise DrogueError(
            f"{where}: no angle columns: pitch_deg and yaw_deg (the effective drogue), or per chute "
            "<chute>_pitch_deg and <chute>_yaw_deg (e.g. chute1_pitch_deg)"
        )
    columns = ["time_s", *(["pitch_deg", "yaw_deg"] if has_effective else []), *[f"{k}_{a}" for k in chutes for a in ("pitch_deg", "yaw_deg")]]
    numeric = {c: _numeric_column(table[c], where, c) for c in columns}
    time = numeric["time_s"]
    if time.size == 0:
        raise DrogueError(f"{where}: no samples")
    if not np.isfinite(time).all():
        raise DrogueError(f"{where}: row {int(np.nonzero(~np.isfinite(time))[0][0]) + 1}: time_s is missing")
    steps = np.diff(time)
    if np.any(steps <= 0):
        i = int(np.nonzero(steps <= 0)[0][0]) + 1
        raise DrogueError(f"{where}: row {i + 1}: time_s {time[i]:.6f} does not increase (the row before has {time[i - 1]:.6f})")
    return AngleSeries(
        bet_s=time,
        pitch_deg=np.array([numeric[f"{k}_pitch_deg"] for k in chutes]).reshape(len(chutes), time.size),
        yaw_deg=np.array([numeric[f"{k}_yaw_deg"] for k in chutes]).reshape(len(chutes), time.size),
        chute_names=tuple(chutes),
        source=source,
        effective_pitch_deg=numeric["pitch_deg"] if has_effective else None,
        effective_yaw_deg=numeric["yaw_deg"] if has_effective else None,
        kind=kind,
        partial_reason=partial,
    )


def _numeric_column(column: pd.Series, where: str, name: str) -> np.ndarray:
    """A column's numbers, blank cells NaN; a cell that is text is an error naming its row."""
    values = pd.to_numeric(column, errors="coerce")
    bad = values.isna() & column.notna() & (column.astype(str).str.strip() != "")
    if bad.any():
        i = int(np.nonzero(bad.to_numpy())[0][0])
        raise DrogueError(f"{where}: row {i + 1}: {name} is {column.iloc[i]!r}, not a number")
    return values.to_numpy(dtype=float)


def _run_angle_table(run: Run, topic: str | None) -> tuple[pd.DataFrame, str, str]:
    """The angle table of a run file (columns as a CSV's), its kind, and a name for messages."""
    if topic is None and "/monte_carlo/bands" in run.topics:
        bands = run.frame("/monte_carlo/bands")
        median = {c[: -len("_p50")]: bands[c] for c in bands.columns if c.endswith("_p50")}
        return pd.DataFrame({"time_s": bands["bet_s"], **median}), "monte_carlo", f"{run.path}: /monte_carlo/bands"
    topics = [topic] if topic else run.topics_with_schema(ANGLES_SCHEMA)
    if not topics:
        raise DrogueError(f"{run.path}: no angle series ({ANGLES_SCHEMA}) topic")
    table = run.frame(topics[0]).rename(columns={"bet_s": "time_s"})
    if "tracking" in run.metadata:
        kind = "tracked"
    elif "simulation" in run.metadata:
        kind = "simulated"
    elif topics[0].startswith("/truth/"):
        kind = "truth"
    else:
        kind = "table"
    return table, kind, f"{run.path}: {topics[0]}"
