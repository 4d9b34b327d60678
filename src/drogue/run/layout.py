"""A Foxglove layout for a run folder (``foxglove_layout.json``): the film with its tracked vents, the tracked and
simulated angles on BET, what the model leaves, and the canopies' range where it was measured.

The layout is the app's own exported form (*Layouts > Import from file*, the ``LayoutData`` Foxglove writes when a
layout is exported): ``configById`` maps each panel's id (``"<panel type>!<name>"``) to its settings, ``layout`` is
the tree that places them (a panel's id, or ``{direction, first, second, splitPercentage}``), beside
``globalVariables`` and ``userNodes``. Its topics come from two of the folder's files, opened
together (every message of a drogue file is logged at its BET on the test's date, so they share one timeline): the
tracked run (``<stem>.mcap``: ``/camera/image`` with ``/camera/annotations``, ``/drogue/angles``, ``/canopy/<chute>``
when the canopies were measured) and the diagnosis (``diagnosis.mcap``: ``/diagnose/residuals``, the identified
model's simulation beside the track, the residual before and after the diagnosed effects). The simulations' own
files are not among them: their ``/drogue/angles`` is the track's topic name, and Foxglove would merge the two.
"""

from __future__ import annotations

import json
from collections.abc import Collection, Mapping
from pathlib import Path
from typing import Any

from drogue.atomic import write_atomic

LAYOUT_NAME = "foxglove_layout.json"
#: One colour per meaning, as in the report (docs/report.md): the track, the model as identified, the model with the
#: diagnosed effects, the residual before and after them.
COLOURS = {"tracked": "#1f77b4", "simulated": "#d62728", "corrected": "#9467bd", "residual": "#ff7f0e", "residual_after": "#2ca02c"}
#: Topics the layout reads, by file: the tracked run's and the diagnosis's.
RUN_TOPICS = ("/camera/image", "/camera/calibration", "/camera/annotations", "/drogue/angles")
DIAGNOSIS_TOPICS = ("/diagnose/residuals",)


def _line(path: str, label: str, colour: str) -> dict[str, Any]:
    """One series of a Plot panel: a message path (``/topic.field``) against the message's log time (its BET)."""
    return {"value": path, "enabled": True, "timestampMethod": "receiveTime", "label": label, "color": colour}


def _plot(title: str, lines: list[dict[str, Any]]) -> dict[str, Any]:
    """A Plot panel's settings (Foxglove's ``PlotConfig``): its series against the log time, synced with the others."""
    return {
        "foxglovePanelTitle": title,
        "paths": lines,
        "showXAxisLabels": True,
        "showYAxisLabels": True,
        "showLegend": True,
        "legendDisplay": "top",
        "showPlotValuesInLegend": True,
        "isSynced": True,
        "xAxisVal": "timestamp",
        "sidebarDimension": 240,
    }


def _angle_plot(axis: str, diagnosis_columns: Collection[str]) -> dict[str, Any]:
    """Tracked, simulated (identified) and corrected (with the diagnosed effects) ``axis`` ('pitch' or 'yaw'), each
    of the diagnosis's series where it wrote it."""
    lines = [_line(f"/drogue/angles.{axis}_deg", "tracked", COLOURS["tracked"])]
    series = (("reference", "simulated (identified)", "simulated"), ("corrected_reference", "with the diagnosed effects", "corrected"))
    for field, label, colour in series:
        if f"{axis}_{field}_deg" in diagnosis_columns:
            lines.append(_line(f"/diagnose/residuals.{axis}_{field}_deg", label, COLOURS[colour]))
    return _plot(f"{axis.capitalize()}, deg: tracked and simulated", lines)


def _split(direction: str, first: Any, second: Any, percent: float = 50.0) -> dict[str, Any]:
    return {"direction": direction, "first": first, "second": second, "splitPercentage": percent}


def foxglove_layout(run_topics: Collection[str], diagnosis_columns: Collection[str], canopy_chutes: Collection[str] = ()) -> dict[str, Any]:
    """The layout of a run folder, its panels those the files hold data for.

    Parameters
    ----------
    run_topics : collection of str
        The tracked run's topics (``/camera/image`` and ``/camera/annotations`` make the film's panel).
    diagnosis_columns : collection of str
        The fields of the diagnosis's ``/diagnose/residuals`` (a corrected series is drawn only where the diagnosis
        selected an effect).
    canopy_chutes : collection of str
        The chutes whose ``/canopy/<chute>`` the run holds (``--canopy``): a plot of their range, m.

    Returns
    -------
    dict
        Foxglove's exported layout (``configById``, ``layout``, ``globalVariables``, ``userNodes``).
    """
    config: dict[str, dict[str, Any]] = {}
    if "/camera/image" in run_topics:
        image: dict[str, Any] = {"imageTopic": "/camera/image"}
        if "/camera/calibration" in run_topics:
            image["calibrationTopic"] = "/camera/calibration"
        if "/camera/annotations" in run_topics:
            image["annotations"] = [{"topic": "/camera/annotations", "schemaName": "foxglove.ImageAnnotations", "settings": {"visible": True}}]
        config["Image!film"] = {"imageMode": image}
    for axis in ("pitch", "yaw"):
        config[f"Plot!{axis}"] = _angle_plot(axis, diagnosis_columns)
    residual = [
        _line(f"/diagnose/residuals.{axis}_residual{suffix}_deg", f"{axis} {what}", COLOURS[colour])
        for suffix, what, colour in (("", "left by the model", "residual"), ("_corrected", "after the diagnosed effects", "residual_after"))
        for axis in ("pitch", "yaw")
        if f"{axis}_residual{suffix}_deg" in diagnosis_columns
    ]
    config["Plot!residual"] = _plot("Residual, deg: tracked minus simulated", residual)
    if canopy_chutes:
        palette = ("#17becf", "#8c564b", "#e377c2", "#7f7f7f")
        lines = [_line(f"/canopy/{name}.range_m", f"{name}", palette[k % len(palette)]) for k, name in enumerate(canopy_chutes)]
        config["Plot!canopy_range"] = _plot("Canopy range (camera to vent), m, where measured", lines)
    plots: Any = "Plot!residual"
    if "Plot!canopy_range" in config:
        plots = _split("column", "Plot!residual", "Plot!canopy_range")
    plots = _split("column", _split("column", "Plot!pitch", "Plot!yaw"), plots, 60.0)
    tree = _split("row", "Image!film", plots, 45.0) if "Image!film" in config else plots
    return {
        "configById": config,
        "layout": tree,
        "globalVariables": {},
        "userNodes": {},
    }


def layout_topics(layout: Mapping[str, Any]) -> set[str]:
    """Every topic a layout names (the plots' message paths' topics, the film panel's image, calibration and
    annotation topics)."""
    topics = set()
    for config in layout["configById"].values():
        for path in config.get("paths", []):
            topics.add(path["value"].split(".", 1)[0])
        image = config.get("imageMode", {})
        topics.update(image[k] for k in ("imageTopic", "calibrationTopic") if k in image)
        topics.update(a["topic"] for a in image.get("annotations", []))
    return topics


def write_foxglove_layout(path: str | Path, run_file: str | Path, diagnosis_file: str | Path) -> Path:
    """Write the layout for a tracked run and its diagnosis (atomically).

    Parameters
    ----------
    path : path
        Where (``<run folder>/foxglove_layout.json``).
    run_file, diagnosis_file : path
        The tracked run (``drogue track``) and its diagnosis (``drogue diagnose --out``).
    """
    from drogue.runfile import CANOPY_SCHEMA, read_run

    run, diagnosis = read_run(run_file), read_run(diagnosis_file)
    columns = [c for c in diagnosis.frame("/diagnose/residuals").columns if c != "log_time_ns"]
    chutes = [topic.removeprefix("/canopy/") for topic in run.topics_with_schema(CANOPY_SCHEMA)]
    layout = foxglove_layout(run.topics, columns, chutes)
    return write_atomic(Path(path), json.dumps(layout, indent=2) + "\n")
