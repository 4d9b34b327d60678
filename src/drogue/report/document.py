"""The report stage: tracked, manual and simulated drogue angles, aligned and overlaid, as a test report.

:func:`build_report` reads a tracked run and any number of other series (simulations,
Monte Carlo runs, manual clicks, published tables), aligns each on the tracked run
(:func:`~drogue.compare.alignment.compare`: tracked(t) = source(t - lag) + bias) and makes
the figures and tables; :func:`write_report` writes them: ``report.html`` (self-contained:
figures embedded, opens from disk with no server), ``report.pdf`` (the same content),
``figures/*.png`` and ``*.svg``, ``tables/*.csv``.

What it holds (the paper's figures 6-11 and its appendix, and what the paper could not
show): the status of the run file on its first line; pitch and yaw against BET with every
source overlaid, before and after the fitted bias and lag; each Monte Carlo as its
5-95 % band with the tracked series over it; the tracks drawn on a frame of the film over
the lens distortion field, coloured by the tracker's uncertainty; tracking quality against
time; a table every 20th frame with each column's minimum and maximum highlighted; the
alignment and oscillation tables; the sync cross-check; the camera-to-attach-point
correction; the provenance of every input.
"""

from __future__ import annotations

import base64
import datetime as dt
import io
import os
from importlib.resources import files
from pathlib import Path

import numpy as np
import pandas as pd

from drogue import __version__
from drogue.angles import AngleSeries
from drogue.atomic import write_atomic
from drogue.compare.alignment import AXES, DEFAULT_MAX_LAG_S, compare
from drogue.diagnose.effects import EFFECTS
from drogue.diagnose.selection import MIN_HELDOUT_GAIN, NOISE_FLOOR_FACTOR, named
from drogue.errors import DrogueError
from drogue.report.figures import (
    CORRECTED_COLOUR,
    GIVEN_COLOUR,
    IDENTIFIED_COLOUR,
    MANUAL_COLOUR,
    PALETTE,
    TRACKED_COLOUR,
    TRUTH_COLOUR,
    Trace,
    angles_figure,
    canopy_state,
    correction_overlay,
    gap_map,
    residuals_figure,
    tracking_quality,
    tracks_on_frame,
)
from drogue.report.headline import flight_line, headline
from drogue.report.pdf import report_pdf
from drogue.report.tables import (
    Report,
    ReportFigure,
    ReportTable,
    Source,
    alignment_table,
    appendix_table,
    header_words,
    manual_table,
    oscillation_table,
    provenance_table,
    summary_display,
    summary_table,
    sync_table,
    tracking_tables,
)
from drogue.runfile import Run, decode_compressed_image, read_angle_series, read_run, run_angle_series, vent_track
from drogue.signal import MIN_EXTREMA_REPORTED
from drogue.timebase import format_clock, log_time_ns_to_bet


def _label(series: AngleSeries, run: Run | None, role: str) -> str:
    stem = Path(series.source).stem
    if run is not None and "simulation" in run.metadata:
        simulation = run.metadata["simulation"]
        model = simulation.get("model", "")
        if role == "monte_carlo":
            return f"Monte Carlo median, {model}, {simulation.get('runs', '?')} runs ({stem})"
        return f"simulated, {model} ({stem})"
    return {"tracked": f"tracked ({stem})", "manual": f"manual ({stem})"}.get(role, f"{series.kind or 'table'} ({stem})")


def _read_source(path: Path, role: str) -> Source:
    kind = "manual" if role == "manual" else None
    run = read_run(path) if path.suffix.lower() == ".mcap" else None
    # manual clicks from `drogue verify` live in the tracked run file's /manual/angles
    topic = "/manual/angles" if role == "manual" and run is not None and "/manual/angles" in run.topics else None
    series = run_angle_series(run, topic, kind=kind) if run is not None else read_angle_series(path, kind=kind)
    if series.kind == "monte_carlo":
        role = "monte_carlo"
    bands = run.frame("/monte_carlo/bands") if role == "monte_carlo" and run is not None else None
    return Source(series=series, label=_label(series, run, role), key=path.stem, path=path, role=role, run=run, bands=bands)


def _frame_image(run: Run, bet_s: np.ndarray, frames: np.ndarray) -> tuple[np.ndarray | None, str]:
    """The stored frame nearest the middle of the run and what it is ("frame 200, BET ..."); (None, "") if it stored none."""
    if "/camera/image" not in run.topics or run.topics["/camera/image"].message_count == 0:
        return None, ""

    middle = run.topics["/camera/image"].message_count // 2
    message = run.message_at("/camera/image", middle)
    stamp = message.get("timestamp", {})
    bet = float(log_time_ns_to_bet(int(stamp.get("sec", 0)) * 1_000_000_000 + int(stamp.get("nsec", 0)), run.test_date))
    k = int(np.argmin(np.abs(bet_s - bet))) if bet_s.size else 0
    return decode_compressed_image(message), f"frame {int(frames[k])}, BET {format_clock(bet)}"


# --- tables -----------------------------------------------------------------------------------


def _summary_notes(report: Report, others: list[Source]) -> list[str]:
    notes = [report.status_line]
    for source in others:
        if source.series.partial_reason:
            notes.append(f"{source.label}: its run file is partial ({source.series.partial_reason}).")
        bias_only = [f"{axis}: {a.lag_note}" for axis, a in source.comparison.axes.items() if not a.lag_fitted]
        if bias_only:
            notes.append(f"{source.label}, no lag fitted: " + "; ".join(bias_only) + ".")
    if any(o.comparison.oscillations["reference"][axis].extrema < MIN_EXTREMA_REPORTED for o in others for axis in AXES):
        notes.append(
            f"A damping ratio or period shown as - rests on fewer than {MIN_EXTREMA_REPORTED} extrema (less than a whole cycle) and is not reported."
        )
    return notes


# --- building ---------------------------------------------------------------------------------


def build_report(
    run_path: str | os.PathLike,
    sims: list = (),
    manual: str | os.PathLike | None = None,
    references: list = (),
    max_lag_s: float = DEFAULT_MAX_LAG_S,
    diagnosis=None,
    identification=None,
) -> Report:
    """Read the inputs, align every source on the tracked run, and make the figures and tables.

    Parameters
    ----------
    run_path : path
        The tracked run file (``track``'s output).
    sims : list of path
        Simulated runs (``drogue simulate``), single or Monte Carlo.
    manual : path, optional
        Manual clicks: an angle series (run file or interchange CSV).
    references : list of path
        Any other angle series (a published table, another tracker), interchange CSV or run file.
    max_lag_s : float
        Lag search range of the alignments, s.
    diagnosis : Diagnosis, optional
        A diagnosis of the run (:func:`drogue.diagnose.diagnosis.diagnose`): adds its section (the verdict,
        the gap map, the ranked effects, before/after overlays of the selected effects).
    identification : Identification, optional
        The scenario identified from the run (:func:`drogue.identify.output_error.identify`): adds its section (the
        fitted numbers with their sigmas and bounds, the warnings, the measured, the scenario's and the fitted flight).

    Raises
    ------
    DrogueError
        An input that cannot be read, a run file that is not a tracked run, or a
        source that does not overlap the tracked run in time (naming both ranges).
    """
    run_path = Path(run_path)
    run = read_run(run_path)
    if "tracking" not in run.metadata:
        raise DrogueError(f"{run_path}: not a tracked run (no 'tracking' metadata): give `track`'s run file first, and simulations with --sim")
    series = run_angle_series(run)
    tracked = Source(series=series, label=_label(series, run, "tracked"), key=run_path.stem, path=run_path, role="tracked", run=run)
    inputs = [(Path(p), "simulated") for p in sims] + ([(Path(manual), "manual")] if manual else []) + [(Path(p), "reference") for p in references]
    others = _aligned_sources(tracked, inputs, max_lag_s)
    partial = run.status == "partial"
    report = Report(
        title=f"Drogue angles: {run_path.stem}",
        status_line=_status_line(run, tracked),
        partial=partial,
        sources=[tracked] + others,
        flight=flight_line(run),
    )
    for source in others:
        report.warnings += [f"{source.label}: {w}" for w in source.comparison.warnings]
        if source.series.partial_reason:
            report.warnings.append(f"{source.label}: its run file is partial ({source.series.partial_reason})")
    _add_figures(report, tracked, others, run)
    report.tables += _comparison_tables(run, tracked, others)
    if identification is not None:
        _add_identification(report, identification)
    if diagnosis is not None:
        _add_diagnosis(report, diagnosis)
    report.tables.append(provenance_table(report.sources))
    report.summary = summary_table(tracked, others)
    report.notes = _summary_notes(report, others)
    report.headline = headline(tracked, others, identification, diagnosis, _tracked_sigma(tracked, run))
    return report


def _aligned_sources(tracked: Source, inputs: list[tuple[Path, str]], max_lag_s: float) -> list[Source]:
    """Every other input read and aligned on the tracked run, each under a key of its own (two of the same name:
    ``sim``, ``sim-2``)."""
    others = []
    for path, role in inputs:
        source = _read_source(path, role)
        comparison = compare(tracked.series, source.series, max_lag_s=max_lag_s, paired=role == "manual")
        key, n = source.key, 2
        while key in {tracked.key} | {o.key for o in others}:
            key, n = f"{source.key}-{n}", n + 1
        others.append(Source(source.series, source.label, key, source.path, source.role, source.run, source.bands, comparison))
    return others


def _status_line(run: Run, tracked: Source) -> str:
    """The report's first line: whether the run file is complete, and what it covers."""
    t = tracked.series.bet_s
    span = f"BET {format_clock(t[0])} to {format_clock(t[-1])}, {t.size} frames"
    if run.status == "partial":
        reason = run.metadata.get("run_status", {}).get("reason", "")
        return f"PARTIAL RUN FILE: {tracked.path.name} is partial ({reason}); this report covers only what it holds ({span})."
    return f"Run file {tracked.path.name} is complete: {span}."


def _comparison_tables(run: Run, tracked: Source, others: list[Source]) -> list[ReportTable]:
    """The alignments, the oscillations, the sample-by-sample appendix, the sync, the tracking's own tables and the
    manual verification's."""
    names = tracked.series.chute_names
    frames = run.frame("/track/" + names[0]).frame.to_numpy() if names else np.arange(tracked.series.bet_s.size)
    tables = [alignment_table(others)] if others else []
    tables += [oscillation_table(tracked, others), appendix_table(tracked, others, frames)]
    sync = sync_table(run)
    if sync is not None:
        tables.append(sync)
    tables += tracking_tables(run)
    manual_run = next((o.run for o in others if o.role == "manual" and o.run is not None and "manual" in o.run.metadata), None)
    if manual_run is not None:
        tables.append(manual_table(manual_run))
    return tables


def _add_identification(report: Report, identification) -> None:
    """The identification section: its summary and warnings, the three flights overlaid, the fitted numbers."""
    report.identification = [identification.summary] + list(identification.warnings)
    report.warnings += [f"identification: {w}" for w in identification.warnings]
    c = identification.curves
    report.figures.append(
        ReportFigure(
            "identification_overlay",
            "The scenario identified from the record",
            "Measured, the scenario flown from its matched start (reference) and the identified scenario "
            "(the start and the free numbers fitted over the whole record); the residuals beneath.",
            correction_overlay(
                c["bet_s"],
                (c["measured_pitch_deg"], c["measured_yaw_deg"]),
                (c["before_pitch_deg"], c["before_yaw_deg"]),
                (c["fitted_pitch_deg"], c["fitted_yaw_deg"]),
                "Measured, the scenario, the identified scenario",
                colours=(GIVEN_COLOUR, IDENTIFIED_COLOUR),
                labels=("the scenario as given", "identified"),
            ),
        )
    )
    rows = [
        {"number": n.key, "before": n.before, "fitted": n.value, "sigma": n.sigma, "low": n.low, "high": n.high, "at_bound": n.at_bound}
        for n in identification.numbers
    ]
    report.tables.append(
        ReportTable(
            "identified",
            "The numbers identified, with their sigmas and bounds",
            pd.DataFrame(rows),
            "Fitted together by output error; sigmas corrected for correlated residuals; a number at its bound "
            "is one the best fit needs beyond what it may physically be.",
        )
    )


def _add_diagnosis(report: Report, diagnosis) -> None:
    """The diagnosis section: its verdict and evidence first, the gap map, the overlay, the effects and windows."""
    report.diagnosis = [diagnosis.verdict] + diagnosis.evidence
    _add_diagnosis_figures(report, diagnosis)
    report.tables += _effect_tables(diagnosis)
    if diagnosis.windows:
        report.tables.append(_windows_table(diagnosis.windows))


def _add_diagnosis_figures(report: Report, diagnosis) -> None:
    """Where the gap lies (the gap map), and the reference before and after the selected effects."""
    table = diagnosis.residuals()
    t = table.bet_s.to_numpy()
    residual = {axis: table[f"{axis}_residual_aligned_deg"].to_numpy() for axis in AXES}
    report.figures.append(
        ReportFigure(
            "gap_map",
            "Where the gap lies: the residual by axis and time",
            "The measured minus the reference, after the comparison's bias and lag, as colour and as "
            "curves; the windows where it concentrates beyond the record's level are outlined.",
            gap_map(t, residual, diagnosis.windows, "The gap, axis by time"),
        )
    )
    corrected = None
    label = ""
    if "pitch_corrected_reference_deg" in table.columns:
        corrected = (table.pitch_corrected_reference_deg.to_numpy(), table.yaw_corrected_reference_deg.to_numpy())
        label = " + ".join(named(diagnosis.selected[-1].effects))
    report.figures.append(
        ReportFigure(
            "diagnosis_overlay",
            "Before and after the selected effects",
            "Measured, the reference, and the reference with the selected effects added (as fitted on the whole record); the residuals beneath.",
            correction_overlay(
                t,
                (table.pitch_measured_deg.to_numpy(), table.yaw_measured_deg.to_numpy()),
                (table.pitch_reference_deg.to_numpy(), table.yaw_reference_deg.to_numpy()),
                corrected,
                "Measured, reference, corrected reference",
                label,
                colours=(IDENTIFIED_COLOUR, CORRECTED_COLOUR),
                labels=("reference", "with the diagnosed effects"),
            ),
        )
    )


def _effect_tables(diagnosis) -> list[ReportTable]:
    """The candidates each fitted alone, the effects selected in order, and the verdict effect by effect."""
    tables = []
    rows = []
    for e in diagnosis.effects:
        rows.append(
            {
                "effect": e.name,
                "side": e.side,
                **{f"{k}": v for k, v in e.params.items()},
                "rms_before_pitch_deg": e.rms_before_deg["pitch"],
                "rms_before_yaw_deg": e.rms_before_deg["yaw"],
                "rms_after_pitch_deg": e.rms_after_deg["pitch"],
                "rms_after_yaw_deg": e.rms_after_deg["yaw"],
                "heldout_before_pitch_deg": e.heldout_rms_before_deg["pitch"],
                "heldout_before_yaw_deg": e.heldout_rms_before_deg["yaw"],
                "heldout_after_pitch_deg": e.heldout_rms_after_deg["pitch"],
                "heldout_after_yaw_deg": e.heldout_rms_after_deg["yaw"],
                "aic_delta": e.aic_delta,
                "bic_delta": e.bic_delta,
            }
        )
    tables.append(
        ReportTable(
            "effects",
            "Candidate effects, each fitted alone, best on withheld data first",
            pd.DataFrame(rows),
            "Each fitted on the whole record (in-sample) and, for each withheld fold of interleaved blocks, on the "
            "others, scored on the fold (withheld); AIC and BIC against the reference alone, on the residual's "
            "effective sample count.",
        )
    )
    steps = [
        {
            "step": k + 1,
            "effect": s.name,
            "heldout_before_deg": s.heldout_before_total_deg,
            "heldout_after_deg": s.heldout_total_deg,
            "bic_delta": s.bic_delta,
            **s.params,
        }
        for k, s in enumerate(diagnosis.selected)
    ]
    tables.append(
        ReportTable(
            "selected",
            "The selected set, one effect at a time",
            pd.DataFrame(steps),
            f"Every set of up to three candidates was fitted jointly; the selected set beats each of its subsets on "
            f"withheld data by at least {100 * MIN_HELDOUT_GAIN:.0f} % and {NOISE_FLOOR_FACTOR:g} times the "
            "measurement's noise, told apart sample by sample. Each row is its best subset with one effect fewer; "
            "the parameters of the last row are the whole set's.",
        )
    )
    if len(diagnosis.alternatives) > 1:
        tables.append(_alternatives_table(diagnosis.alternatives))
    actions = [
        {
            "effect": a["effect"],
            "parameters": ", ".join(f"{k} {v:.4g} ± {a['param_sigmas'].get(k, float('nan')):.2g}" for k, v in a["params"].items()),
            "not identifiable": "; ".join(f"{k}: {why}" for k, why in a["unidentified"].items()),
            "what to do": a["action"],
        }
        for a in diagnosis.actions()
    ]
    if actions:
        tables.append(
            ReportTable(
                "verdict",
                "The verdict, effect by effect: what to do",
                pd.DataFrame(actions),
                "Each selected effect's parameters from the whole set's joint fit; a parameter the record "
                "does not pin is not given as a value to apply. Fits set aside as the start absorbing the "
                "gap are named too.",
                records=True,
            )
        )
    return tables


def _alternatives_table(alternatives) -> ReportTable:
    """The sets the record cannot tell apart, the selected first, each with what would tell it from the first."""
    rows = [
        {
            "rank": k + 1,
            "effects": " + ".join(a.effects),
            "withheld RMS (deg)": a.fit.heldout_total_deg,
            "parameters": ", ".join(f"{n} {a.fit.params[n]:.4g} ± {a.fit.param_sigmas[n]:.2g}" for e in a.effects for n in EFFECTS[e].params),
            "told apart by": "" if k == 0 else "; ".join([*([f"a record of {a.record_s:.1f} s"] if a.record_s else []), *a.separate]),
        }
        for k, a in enumerate(alternatives)
    ]
    return ReportTable(
        "alternatives",
        "Sets the record cannot tell apart",
        pd.DataFrame(rows),
        "Each predicts the withheld blocks as well as the best within the noise; ranked by the fewest effects. "
        "The record length at which each would part from the first is flown on from the scenario.",
        records=True,
    )


def _windows_table(windows) -> ReportTable:
    """Where in time the gap concentrates: each window's axis, span (BET) and size."""
    rows = [
        {"axis": w.axis, "from": format_clock(w.t_start_s), "to": format_clock(w.t_end_s), "rms_deg": w.rms_deg, "excess_deg": w.excess_deg}
        for w in windows
    ]
    return ReportTable("windows", "Where in time the gap concentrates", pd.DataFrame(rows))


def _tracked_sigma(tracked: Source, run: Run) -> dict[str, np.ndarray] | None:
    """The tracked run's standard uncertainty per sample and axis (effective drogue), deg."""
    angles = run.frame("/drogue/angles")
    if not {"sigma_pitch_deg", "sigma_yaw_deg"} <= set(angles.columns) or len(angles) != tracked.series.bet_s.size:
        return None
    return {"pitch": angles.sigma_pitch_deg.to_numpy(float), "yaw": angles.sigma_yaw_deg.to_numpy(float)}


def _add_figures(report: Report, tracked: Source, others: list[Source], run: Run) -> None:
    """The report's figures: the angles of every source, then what the film itself shows."""
    _add_angle_figures(report, tracked, others, run)
    _add_film_figures(report, tracked, others, run)


def _add_angle_figures(report: Report, tracked: Source, others: list[Source], run: Run) -> None:
    """Every source's angles before and after alignment, the residuals, each Monte Carlo's band."""
    colours = iter(PALETTE)
    span = (float(tracked.series.bet_s[0]), float(tracked.series.bet_s[-1]))  # the figures show the film's span
    sigma = _tracked_sigma(tracked, run)
    traces = [Trace(tracked.series, tracked.label, TRACKED_COLOUR, sigma=sigma)]
    aligned = [Trace(tracked.series, tracked.label, TRACKED_COLOUR, sigma=sigma)]
    residuals, tracker_checks = [], []  # against the models and tables; against the truth and the clicks
    for source in others:
        sparse = source.series.bet_s.size > 1 and float(np.median(np.diff(source.series.bet_s))) > 0.02
        colour = MANUAL_COLOUR if source.role == "manual" else TRUTH_COLOUR if source.series.kind == "truth" else next(colours, "#777777")
        style = "points" if sparse or source.role == "manual" else "dashed" if source.series.kind == "truth" else "line"
        shifts = {axis: (a.lag_s, a.bias_deg) for axis, a in source.comparison.axes.items()}
        traces.append(Trace(source.series, source.label, colour, style))
        label = ", ".join(
            f"{axis} {a.bias_deg:+.2f} deg" + (f" / {a.lag_s:+.3f} s" if a.lag_fitted else " (bias only)")
            for axis, a in source.comparison.axes.items()
        )
        aligned.append(Trace(source.series, f"{source.label} aligned ({label})", colour, style, shifts, source.comparison.overlap_s))
        if source.role == "manual":  # the clicks' own frames: the track there less the click, after the bias
            t = source.series.bet_s
            track_at = [np.interp(t, tracked.series.bet_s, tracked.series.axis(axis)) for axis in AXES]
            pitch, yaw = (track_at[k] - source.series.axis(axis) - source.comparison.axes[axis].bias_deg for k, axis in enumerate(AXES))
        else:
            table = source.comparison.aligned_table()
            t, pitch, yaw = table.bet_s.to_numpy(), table.pitch_residual_after_deg.to_numpy(), table.yaw_residual_after_deg.to_numpy()
        grade = tracker_checks if source.role == "manual" or source.series.kind == "truth" else residuals
        grade.append((source.label, colour, "points" if style == "points" else "line", t, pitch, yaw))
    how = {"manual": "clicked", "simulated": "simulated", "reference": "as the other sources give them"}
    kinds = ["tracked"] + list(dict.fromkeys(how[o.role] for o in others if o.role in how))
    said = kinds[0] if len(kinds) == 1 else ", ".join(kinds[:-1]) + " and " + kinds[-1]
    band_note = " The tracked run's +-2 sigma band is shaded (hundredths of a degree: at this scale it is the line's width)." if sigma else ""
    report.figures.append(
        ReportFigure(
            "angles_before",
            "Drogue pitch and yaw against BET, every source",
            "The effective drogue (the normalized mean of the chutes' directions) at the attach point, "
            f"{said}, before any alignment (the paper's figures 8 and 10).{band_note}",
            angles_figure(
                traces, "Effective drogue angles, as measured and simulated" if others else "Effective drogue angles, as tracked", span_s=span
            ),
        )
    )
    if others:
        report.figures.append(
            ReportFigure(
                "angles_after",
                "After the fitted bias and lag",
                "Each source moved by its own fitted lag and bias per axis onto the tracked run "
                "(the paper's figures 9 and 11, where the shifts were chosen by eye), drawn where it "
                "was aligned.",
                angles_figure(aligned, "Effective drogue angles, each source aligned on the tracked run", span_s=span),
            )
        )
        band = (tracked.series.bet_s, sigma["pitch"], sigma["yaw"]) if sigma else None
        report.figures += _residual_figures(residuals, tracker_checks, band, span)
    for source in others:
        if source.bands is not None:
            name = f"monte_carlo_{len([f for f in report.figures if f.name.startswith('monte_carlo')]) + 1}"
            report.figures.append(
                ReportFigure(
                    name,
                    f"{source.label}: the 5-95 % band and the tracked run",
                    "The Monte Carlo's 5th to 95th percentile of the effective angles per sample, its "
                    "median dashed, the tracked run over it with its own +-2 sigma band.",
                    angles_figure(
                        [Trace(tracked.series, tracked.label, TRACKED_COLOUR, sigma=sigma)], source.label, source.bands, "Monte Carlo", span_s=span
                    ),
                )
            )


def _residual_figures(residuals: list, tracker_checks: list, band, span) -> list[ReportFigure]:
    """The residual against the simulations and tables, and apart, at its own scale, against the truth and clicks."""
    figures = []
    if residuals:
        figures.append(
            ReportFigure(
                "residuals",
                "The residual against BET, after alignment",
                "The tracked run minus each simulation or table after its fitted bias and lag, per axis, "
                "over the tracked run's own +-2 sigma (grey): a residual outside the band is the "
                "sources' disagreement, not the tracker's noise.",
                residuals_figure(residuals, band, "Tracked minus each aligned source", span),
            )
        )
    if tracker_checks:
        figures.append(
            ReportFigure(
                "tracker_residual",
                "The tracker against the truth and the clicks, at its own scale",
                "The tracked run minus each measurement-grade reference (a synthetic film's truth, manual "
                "clicks at their own frames) after its fitted bias, per axis, at the scale of the tracker's "
                "own error, over the tracked run's +-2 sigma (grey): the band should hold about 95 % of it.",
                residuals_figure(tracker_checks, band, "Tracked minus the truth and the clicks", span),
            )
        )
    return figures


def _add_film_figures(report: Report, tracked: Source, others: list[Source], run: Run) -> None:
    """What the film shows: the tracks over the lens's field, the canopies' own state (beside each simulation's
    prediction of it), the tracking's quality."""
    span = (float(tracked.series.bet_s[0]), float(tracked.series.bet_s[-1]))
    tracks = {name: vent_track(run, name) for name in tracked.series.chute_names if f"/track/{name}" in run.topics}
    camera = run.camera()
    if camera is not None and tracks:
        frames = next(iter(tracks.values())).frame.to_numpy()
        image, underneath = _frame_image(run, tracked.series.bet_s, frames)
        report.figures.append(
            ReportFigure(
                "tracks_on_frame",
                "The vents' tracks on the film, over the lens distortion field",
                "Every measured vent position (film pixels, as distorted by the lens), one colour per "
                f"chute, on {underneath or 'no stored frame'}; the contours and arrows show how far "
                "the lens moves each pixel from its ideal place (the paper's figure 6). The "
                "uncertainty per frame is in the tracking quality figure.",
                tracks_on_frame(camera, image, tracks, "Vent tracks and lens distortion", underneath),
            )
        )
    canopies = {name: run.frame(f"/canopy/{name}") for name in tracked.series.chute_names if f"/canopy/{name}" in run.topics}
    if canopies:
        predicted = [(o.label, o.run.frame("/sim/canopy")) for o in others if o.run is not None and "/sim/canopy" in o.run.topics]
        report.figures.append(
            ReportFigure(
                "canopy_state",
                "The canopies' own state against time",
                "Per chute, from its rim fitted on every frame (`track --canopy`): the range to the canopy "
                "under a constant inflated diameter, with its +-2 sigma band"
                + (", each simulation's predicted range dashed (its model's riser: stretching, or at the trailing distance)" if predicted else "")
                + "; the angular diameter; the axis's tilt from the line of sight (a breathing canopy moves the range "
                "as much as its diameter changes: from one camera, size alone cannot tell them apart).",
                canopy_state(canopies, "Canopy range, size and tilt", predicted, span),
            )
        )
    if tracks:
        report.figures.append(
            ReportFigure(
                "tracking_quality",
                "Tracking quality against time",
                "Per chute: the correlation peak's score, the vent's uncertainty, the peak-to-sidelobe "
                "ratio, the forward-backward disagreement and the status; spans where a vent was not "
                "measured are shaded.",
                tracking_quality(tracks, "Tracking quality"),
            )
        )


# --- writing ----------------------------------------------------------------------------------


def _styled_html(table: ReportTable) -> str:
    """A table as HTML, numbers rounded, the ``highlight`` columns' minimum and maximum marked; headers in words
    (breaking between them) and text cells wrap, so that a wide table fits the page."""
    frame = table.frame
    numeric = [c for c in frame.columns if pd.api.types.is_float_dtype(frame[c])]
    text = [c for c in frame.columns if pd.api.types.is_object_dtype(frame[c])]
    styler = frame.style.hide(axis="index").format({c: "{:.4g}" for c in numeric}, na_rep="")
    styler = styler.format_index(lambda name: header_words(str(name)), axis="columns")
    if text:
        styler = styler.set_properties(subset=text, **{"white-space": "normal", "text-align": "left"})
    if table.highlight:
        subset = [c for c in table.highlight if c in frame.columns]
        styler = styler.highlight_min(subset=subset, props="background-color: #fff176").highlight_max(
            subset=subset, props="background-color: #a5d6a7"
        )
    return styler.set_table_attributes('class="data"').to_html()


def write_report(report: Report, out_dir: str | os.PathLike) -> dict[str, list[str]]:
    """Write ``report.html``, ``report.pdf``, ``figures/*.png|svg`` and ``tables/*.csv`` into ``out_dir``.

    Everything is rendered in memory first, so a report that fails to render touches no file;
    then every file is written under a temporary name and renamed into place.

    Returns
    -------
    dict
        ``html``, ``pdf``, ``figures``, ``tables``: the paths written.
    """
    from jinja2 import Environment, select_autoescape  # jinja2 at first use: only a page written from a template needs it

    out = Path(out_dir)
    contents: dict[Path, bytes] = {}
    written: dict[str, list[str]] = {"html": [], "pdf": [], "figures": [], "tables": []}
    figures = []
    for f in report.figures:
        png, svg = out / "figures" / f"{f.name}.png", out / "figures" / f"{f.name}.svg"
        buffer = io.BytesIO()
        f.figure.savefig(buffer, format="png", dpi=110)
        contents[png] = buffer.getvalue()
        # the layout is settled by the first drawing: the SVG and the PDF page keep it instead of working it out again
        f.figure.set_layout_engine("none")
        buffer = io.BytesIO()
        f.figure.savefig(buffer, format="svg")
        contents[svg] = buffer.getvalue()
        written["figures"] += [str(png), str(svg)]
        figures.append({"name": f.name, "title": f.title, "caption": f.caption, "png": base64.b64encode(contents[png]).decode("ascii")})
    tables = []
    for t in report.tables:
        target = out / "tables" / f"{t.name}.csv"
        contents[target] = t.frame.to_csv(index=False, float_format="%.10g").encode()
        written["tables"].append(str(target))
        records = (
            [
                {header_words(k): ("" if isinstance(v, float) and not np.isfinite(v) else v) for k, v in row.items()}
                for row in t.frame.to_dict("records")
            ]
            if t.records
            else None
        )
        tables.append({"name": t.name, "title": t.title, "caption": t.caption, "html": _styled_html(t), "records": records})
    summary = None
    if report.summary is not None:
        contents[out / "tables" / "summary.csv"] = report.summary.frame.to_csv(index=False, float_format="%.10g").encode()
        written["tables"].append(str(out / "tables" / "summary.csv"))
        shown = ReportTable("summary", report.summary.title, summary_display(report.summary))
        summary = {"caption": report.summary.caption, "html": _styled_html(shown)}
    templates = files("drogue.report") / "templates"
    environment = Environment(autoescape=select_autoescape(["html"]))
    page = environment.from_string((templates / "report.html").read_text(encoding="utf-8"))

    html = page.render(
        report=report,
        figures=figures,
        tables=tables,
        css=(templates / "report.css").read_text(encoding="utf-8"),
        summary=summary,
        notes=report.notes,
        sources=[{"label": s.label, "key": s.key, "role": s.role, "file": str(s.path)} for s in report.sources],
        version=__version__,
        created=dt.datetime.now(dt.UTC).isoformat(timespec="seconds"),
    )
    contents[out / "report.html"] = html.encode("utf-8")
    written["html"].append(str(out / "report.html"))
    contents[out / "report.pdf"] = report_pdf(report)
    written["pdf"].append(str(out / "report.pdf"))
    for path, data in contents.items():
        write_atomic(path, data)
    return written
