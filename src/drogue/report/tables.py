"""The report's records (its sources, figures, tables and the whole) and its tables: the alignment, the
oscillations, the appendix every 20th frame, the sync, the tracking, the manual clicks, the provenance and the
summary, each a :class:`ReportTable` built from the sources (no I/O)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from drogue.angles import AngleSeries
from drogue.compare.alignment import AXES, Comparison
from drogue.runfile import Run, sha256_file
from drogue.signal import MIN_EXTREMA_REPORTED, fit_oscillation
from drogue.timebase import format_clock

#: Rows of the appendix table: every 20th frame, as the paper's Appendix A.
APPENDIX_EVERY = 20


@dataclass(frozen=True)
class Source:
    """One input of the report.

    Attributes
    ----------
    series : AngleSeries
    label : str
        As the legends name it.
    key : str
        A short unique name the tables use (the file's stem).
    path : Path
    role : str
        "tracked", "simulated", "monte_carlo", "manual" or "reference".
    run : Run or None
        The run file, when the input is one.
    bands : DataFrame or None
        A Monte Carlo's ``/monte_carlo/bands``.
    comparison : Comparison or None
        The tracked run aligned on this source (None for the tracked run itself).
    """

    series: AngleSeries
    label: str
    key: str
    path: Path
    role: str
    run: Run | None = None
    bands: pd.DataFrame | None = None
    comparison: Comparison | None = None


@dataclass(frozen=True)
class ReportFigure:
    name: str
    title: str
    caption: str
    figure: Figure


@dataclass(frozen=True)
class ReportTable:
    """A table of the report; ``highlight`` columns get their minimum and maximum marked."""

    name: str
    title: str
    frame: pd.DataFrame
    caption: str = ""
    highlight: tuple[str, ...] = ()
    records: bool = False
    """Shown as one block of ``field: value`` lines per row (long values wrap), not as columns."""


@dataclass
class Report:
    """A report's content, before it is written (:func:`write_report`).

    Attributes
    ----------
    title : str
    status_line : str
        The first line: whether the tracked run file is complete, or partial and why.
    partial : bool
    sources : list of Source
        The tracked run first.
    figures : list of ReportFigure
    tables : list of ReportTable
    warnings : list of str
    diagnosis : list of str
        A diagnosis' verdict and its evidence, when the report has one.
    summary : ReportTable or None
        The key figures per source (the page's and the PDF's first table): bias, lag, RMS
        before and after, amplitude ratio, damping ratio and period where reported.
    flight : str
        The flight the film is of, and its date.
    headline : list of str
        What the report says first, in sentences with numbers (:mod:`drogue.report.headline`).
    """

    title: str
    status_line: str
    partial: bool
    sources: list[Source]
    figures: list[ReportFigure] = field(default_factory=list)
    tables: list[ReportTable] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    diagnosis: list[str] = field(default_factory=list)
    identification: list[str] = field(default_factory=list)
    summary: ReportTable | None = None
    flight: str = ""
    headline: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    """The summary's sentences: what is partial, which alignments are bias only, the diagnosis' verdict."""


def _nearest(series: AngleSeries, bet_s: np.ndarray, tolerance_s: float) -> tuple[np.ndarray, np.ndarray]:
    """A series' effective pitch and yaw at its sample nearest each BET, NaN where none lies within tolerance."""
    t = series.bet_s
    k = np.clip(np.searchsorted(t, bet_s), 1, max(t.size - 1, 1))
    k = np.where(np.abs(t[k - 1] - bet_s) <= np.abs(t[np.minimum(k, t.size - 1)] - bet_s), k - 1, np.minimum(k, t.size - 1))
    near = np.abs(t[k] - bet_s) <= tolerance_s
    return np.where(near, series.effective_pitch_deg[k], np.nan), np.where(near, series.effective_yaw_deg[k], np.nan)


def appendix_table(tracked: Source, others: list[Source], frames: np.ndarray, every: int = APPENDIX_EVERY) -> ReportTable:
    """Every ``every``-th frame: frame, BET and each source's effective pitch and yaw (the paper's Appendix A).

    A source is shown at a frame only where it has a sample within half a frame period of the
    frame's BET (no value is interpolated for the table).
    """
    t = tracked.series.bet_s
    step = float(np.median(np.diff(t))) if t.size > 1 else 0.005
    rows = np.arange(0, t.size, every)
    table = {"frame": frames[rows].astype(int), "BET": [format_clock(b) for b in t[rows]]}
    highlight = []
    for source in [tracked] + others:
        pitch, yaw = _nearest(source.series, t[rows], step / 2 + 1e-6)
        table[f"{source.key} pitch, deg"] = pitch
        table[f"{source.key} yaw, deg"] = yaw
        highlight += [f"{source.key} pitch, deg", f"{source.key} yaw, deg"]
    return ReportTable(
        "appendix",
        f"Effective drogue angles every {every}th frame",
        pd.DataFrame(table),
        "Each column's minimum is marked yellow and its maximum green, as in the paper's appendix; "
        "a source is shown only at frames it has a sample for (within half a frame).",
        tuple(highlight),
    )


def alignment_table(sources: list[Source]) -> ReportTable:
    rows = []
    for source in sources:
        c = source.comparison
        if c is None:
            continue
        groups = [("effective", c.axes)] + list(c.chutes.items())
        for chute, axes in groups:
            for axis, a in axes.items():
                rows.append(
                    {
                        "source": source.key,
                        "drogue": chute,
                        "axis": axis,
                        "bias_deg": a.bias_deg,
                        "bias_sigma_deg": a.bias_sigma_deg,
                        "lag_s": a.lag_s if a.lag_fitted else math.nan,
                        "lag_sigma_s": a.lag_sigma_s,
                        "amplitude_ratio": a.amplitude_ratio,
                        "rms_before_deg": a.rms_before_deg,
                        "rms_after_deg": a.rms_after_deg,
                        "samples": a.samples,
                        **{f"left_out_{k}": v for k, v in a.left_out.items()},
                        "note": a.lag_note,
                    }
                )
    return ReportTable(
        "alignment",
        "Alignment on the tracked run: tracked(t) = source(t - lag) + bias",
        pd.DataFrame(rows),
        "Least-squares bias and lag per axis, fitted together, with their standard uncertainties (corrected for "
        "correlated residuals); RMS difference before and after; the samples used and those left out. Where the "
        "record cannot carry a lag (too few samples, no extremum, a lag the fit cannot tell from the bias) the bias "
        "alone is fitted and the note says why. Manual clicks are paired with the track at their own frames (bias "
        "only): their bias is the tracker minus the clicks, the negative of verify's manual - tracker.",
    )


def oscillation_table(tracked: Source, others: list[Source]) -> ReportTable:
    rows = []
    t0, t1 = tracked.series.bet_s[0], tracked.series.bet_s[-1]
    for source in [tracked] + others:
        window = (source.series.bet_s >= t0) & (source.series.bet_s <= t1)
        for axis in AXES:
            o = fit_oscillation(source.series.bet_s[window], source.series.axis(axis)[window])
            shown = o.reported
            rows.append(
                {
                    "source": source.key,
                    "axis": axis,
                    "period_s": o.period_s if shown else math.nan,
                    "damping_ratio": o.damping_ratio if shown else math.nan,
                    "log_decrement_period_s": o.log_decrement_period_s if shown else math.nan,
                    "log_decrement_damping_ratio": o.log_decrement_damping_ratio if shown else math.nan,
                    "extrema": o.extrema,
                    "samples": o.samples,
                    "note": o.note(),
                }
            )
    return ReportTable(
        "oscillation",
        "Period and damping over the tracked run's span",
        pd.DataFrame(rows),
        f"A damped-sinusoid fit, cross-checked by the logarithmic decrement of the extrema; reported from "
        f"{MIN_EXTREMA_REPORTED} extrema (a whole cycle) up, since half a cycle bends both figures at will.",
    )


def sync_table(run: Run) -> ReportTable | None:
    if "sync" not in run.metadata:
        return None
    used = run.metadata["sync"].get("used", "")
    offset = run.metadata_json("sync", "bet_minus_film_s", None)
    rows = [
        {
            "correspondence": used,
            "role": "used",
            "disagreement_s": 0.0,
            "disagreement_frames": 0.0,
            "note": f"BET = film time + {format_clock(offset)}" if isinstance(offset, (int, float)) else "",
        }
    ]
    for check in run.metadata_json("sync", "checks", []):
        rows.append(
            {
                "correspondence": check.get("label", ""),
                "role": "cross-check",
                "disagreement_s": check.get("disagreement_s"),
                "disagreement_frames": check.get("disagreement_frames"),
                "note": check.get("note", ""),
            }
        )
    return ReportTable(
        "sync",
        "Film time to BET: the relation used and every cross-check",
        pd.DataFrame(rows),
        "; ".join(run.metadata_json("sync", "warnings", [])) or "No correspondence disagrees with the one used.",
    )


def tracking_tables(run: Run) -> list[ReportTable]:
    chutes = run.metadata_json("tracking", "chutes", {})
    if not chutes:
        return []
    summary = pd.DataFrame([{"chute": name, **{k: v for k, v in c.items() if not k.startswith("attach_")}} for name, c in chutes.items()])
    correction = pd.DataFrame(
        [
            {"chute": name, "mean_deg": c.get("attach_correction_mean_deg"), "max_deg": c.get("attach_correction_max_deg")}
            for name, c in chutes.items()
        ]
    )
    tables = [
        ReportTable("tracking_summary", "Tracking: frames per status, keyframe renewals, uncertainty, forward-backward drift", summary),
        ReportTable(
            "attach_correction",
            "Camera-to-attach-point correction",
            correction,
            "The angle between the camera ray to the vent and the riser direction from the drogue's attach point: what "
            "the paper's manual method took as zero (its limitation 3).",
        ),
    ]
    if run.hand_marks:
        reports = {(r["mark"]["frame"], r["mark"]["chute"]): r for r in run.metadata_json("tracking", "corrections", []) or []}
        rows = []
        for m in run.hand_marks:
            r = reports.get((m["frame"], m["chute"]), {})
            span = r.get("changed_frames")
            rows.append(m | {"from_tracker_px": r.get("distance_px"), "far": r.get("far"), "changed_frames": f"{span[0]}..{span[1]}" if span else ""})
        tables.append(
            ReportTable(
                "hand_marks",
                "Corrected by hand: the marks the track passes through",
                pd.DataFrame(rows),
                f"This track was corrected by hand from {len(rows)} mark{'s' * (len(rows) != 1)} (track --marks): on a marked frame the vent is the "
                "mark (status marked); the tracker was re-run from each mark forwards and backwards. A mark's distance from the "
                "tracker's vent is given where it was made (blank: the mark was already in the track it corrected).",
            )
        )
    return tables


def manual_table(run: Run) -> ReportTable:
    """The agreement of the manual clicks (``drogue verify``) with the tracker, and of the two manual methods."""
    rows = [{"comparison": "manual - tracker", **a} for a in run.metadata_json("manual", "agreement", [])]
    rows += [{"comparison": "paper's method - camera model", **a} for a in run.metadata_json("manual", "methods_difference", [])]
    for row in rows:
        low, high = row.pop("limits_of_agreement_deg", [None, None])
        row |= {"limit_low_deg": low, "limit_high_deg": high}
    where = run.metadata_json("manual", "where", {})
    caption = (
        "Bias, RMS, largest difference and Bland-Altman limits (bias -+ 1.96 sd) of the manual clicks' angles (the camera "
        "model) against the tracker's at the same frames, and of the paper's manual method (equations 13-18) against the "
        "camera model."
    )
    correlation = where.get("image_radius_spearman") or {}
    if any(v is not None for v in correlation.values()):
        caption += (
            " Rank correlation of the disagreement with the vents' distance from the principal point: "
            + ", ".join(f"{axis} {v:+.2f}" for axis, v in correlation.items() if v is not None)
            + "."
        )
    return ReportTable("manual_agreement", "Manual clicks against the tracker", pd.DataFrame(rows), caption)


def provenance_table(sources: list[Source]) -> ReportTable:
    rows = []
    for source in sources:
        record = source.run.metadata.get("provenance", {}) if source.run is not None else {}
        status = source.run.status if source.run is not None else "table"
        rows.append(
            {
                "input": source.key,
                "role": source.role,
                "file": str(source.path),
                "sha256": sha256_file(source.path),
                "status": status,
                "drogue_version": record.get("drogue_version", ""),
                "git_commit": record.get("git_commit", ""),
                "created_utc": record.get("created_utc", ""),
                "command_line": record.get("command_line", ""),
            }
        )
    return ReportTable("provenance", "Provenance of every input", pd.DataFrame(rows), records=True)


def summary_table(tracked: Source, others: list[Source]) -> ReportTable:
    """The comparison's key figures per source and axis (effective drogue): what the report's first page shows."""
    rows = []
    for source in [tracked] + others:
        c = source.comparison
        for axis in AXES:
            if c is None:  # the tracked run: its own period and damping over its span
                o = fit_oscillation(source.series.bet_s, source.series.axis(axis))
                a = None
            else:
                o, a = c.oscillations["reference"][axis], c.axes[axis]
            rows.append(
                {
                    "source": source.key,
                    "role": source.role,
                    "axis": axis,
                    "bias_deg": a.bias_deg if a else math.nan,
                    "bias_sigma_deg": a.bias_sigma_deg if a else math.nan,
                    "lag_s": a.lag_s if a and a.lag_fitted else math.nan,
                    "lag_sigma_s": a.lag_sigma_s if a and a.lag_fitted else math.nan,
                    "rms_before_deg": a.rms_before_deg if a else math.nan,
                    "rms_after_deg": a.rms_after_deg if a else math.nan,
                    "amplitude_ratio": a.amplitude_ratio if a else math.nan,
                    "damping_ratio": o.damping_ratio if o.reported else math.nan,
                    "period_s": o.period_s if o.reported else math.nan,
                    "extrema": o.extrema,
                    "lag_note": a.lag_note if a else "",
                }
            )
    return ReportTable(
        "summary",
        "Summary: each source against the tracked run",
        pd.DataFrame(rows),
        "Per source and axis of the effective drogue: the bias and lag of tracked(t) = source(t - lag) + bias with "
        "their standard uncertainties, the RMS difference before and after the alignment, the amplitude ratio, and "
        "the source's damping ratio and period over the overlap (the tracked run's over its span) where the record "
        "holds a whole cycle.",
    )


def plus_minus(value: float, sigma: float, digits: int = 3) -> str:
    """``value ± sigma`` with the sigma's two significant digits and the value to the same decimal place (never
    ``+0.0000 ± 0.0000`` for 2.9e-5 ± 2.1e-5: ``+0.000029 ± 0.000021``), at least ``digits`` decimals; "" for a
    value that is not finite, the value alone (``digits`` decimals) for a sigma that is not."""
    if not np.isfinite(value):
        return ""
    if not np.isfinite(sigma):
        return f"{value:+.{digits}f}"
    if sigma > 0:
        digits = max(digits, 1 - int(np.floor(np.log10(sigma))))
    return f"{value:+.{digits}f} ± {sigma:.{digits}f}"


def summary_display(summary: ReportTable) -> pd.DataFrame:
    """The summary as it is read: each figure with its uncertainty in one cell, what is not reported said so."""
    pm = plus_minus

    rows = []
    for r in summary.frame.to_dict("records"):
        tracked = r["role"] == "tracked"
        rows.append(
            {
                "source": r["source"],
                "role": r["role"],
                "axis": r["axis"],
                "bias, deg": "" if tracked else pm(r["bias_deg"], r["bias_sigma_deg"], 3),
                "lag, s": "" if tracked else pm(r["lag_s"], r["lag_sigma_s"], 4) or "bias only",
                "RMS before -> after, deg": "" if tracked else f"{r['rms_before_deg']:.3f} -> {r['rms_after_deg']:.3f}",
                "amplitude ratio": "" if tracked else f"{r['amplitude_ratio']:.3f}",
                "damping ratio": f"{r['damping_ratio']:.4f}" if np.isfinite(r["damping_ratio"]) else f"- ({r['extrema']} extrema)",
                "period, s": f"{r['period_s']:.3f}" if np.isfinite(r["period_s"]) else "-",
            }
        )
    return pd.DataFrame(rows)


#: Units as a column key ends in them, longest first, and as they are read.
_UNITS = (("_deg_s", "deg/s"), ("_m_s", "m/s"), ("_kg_m2", "kg m²"), ("_deg", "deg"), ("_px", "px"), ("_s", "s"), ("_m", "m"), ("_m2", "m²"))
#: Words of column keys as the field writes them.
_WORDS = {
    "rms": "RMS",
    "fb": "forward-backward",
    "aic": "AIC",
    "bic": "BIC",
    "cmq": "Cmq",
    "heldout": "withheld",
    "bet": "BET",
    "sha256": "SHA-256",
    "utc": "UTC",
    "sigma": "sigma",
    "cds": "CdS",
    "45deg": "45 deg",
}


def header_words(key: str) -> str:
    """A column key in words, its unit after a comma: ``rms_before_pitch_deg`` -> ``RMS before pitch, deg``,
    ``fb_max_px`` -> ``forward-backward max, px``; a header already in words is kept."""
    if "_" not in key:
        return _WORDS.get(key, key)
    unit = ""
    for suffix, words in _UNITS:
        if key.endswith(suffix) and len(key) > len(suffix):
            key, unit = key[: -len(suffix)], words
            break
    text = " ".join(_WORDS.get(part, part) for part in key.split("_") if part)
    return f"{text}, {unit}" if unit else text
