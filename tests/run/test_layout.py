"""The Foxglove layout of a run folder: Foxglove's exported form, its panels placed once each, only fields that exist."""

from __future__ import annotations

import json
from pathlib import Path

import jsonschema
import pytest

from drogue.run.layout import foxglove_layout, layout_topics

SCHEMA = json.loads((Path(__file__).with_name("foxglove_layout.schema.json")).read_text())
RUN_TOPICS = ("/camera/calibration", "/drogue/angles", "/track/chute1", "/track/chute2", "/camera/image", "/camera/annotations")
COLUMNS = ("bet_s", "pitch_measured_deg", "yaw_measured_deg", "pitch_reference_deg", "yaw_reference_deg", "pitch_residual_deg", "yaw_residual_deg")
CORRECTED = ("pitch_corrected_reference_deg", "yaw_corrected_reference_deg", "pitch_residual_corrected_deg", "yaw_residual_corrected_deg")


def placed(node) -> list[str]:
    """The panel ids of a layout tree, left to right."""
    return [node] if isinstance(node, str) else placed(node["first"]) + placed(node["second"])


def check(layout: dict) -> None:
    """Valid against Foxglove's layout format, and every panel configured is placed, once."""
    jsonschema.validate(layout, SCHEMA)
    assert sorted(placed(layout["layout"])) == sorted(layout["configById"])
    json.dumps(layout)  # plain JSON values


@pytest.mark.parametrize("columns", [COLUMNS, COLUMNS + CORRECTED])
@pytest.mark.parametrize("chutes", [(), ("chute1", "chute2")])
def test_the_layout_is_foxgloves_format_with_every_panel_placed_once(columns, chutes):
    layout = foxglove_layout(RUN_TOPICS, columns, chutes)
    check(layout)
    assert layout["configById"]["Image!film"]["imageMode"] == {
        "imageTopic": "/camera/image",
        "calibrationTopic": "/camera/calibration",
        "annotations": [{"topic": "/camera/annotations", "schemaName": "foxglove.ImageAnnotations", "settings": {"visible": True}}],
    }
    assert ("Plot!canopy_range" in layout["configById"]) == bool(chutes)


def test_a_series_the_diagnosis_did_not_write_is_not_plotted():
    without = foxglove_layout(RUN_TOPICS, COLUMNS)
    fields = {p["value"] for c in without["configById"].values() for p in c.get("paths", [])}
    assert "/diagnose/residuals.pitch_reference_deg" in fields and "/drogue/angles.pitch_deg" in fields
    assert not any("corrected" in f for f in fields)  # no effect selected: nothing corrected to draw
    with_effects = foxglove_layout(RUN_TOPICS, COLUMNS + CORRECTED)
    residual = [p["value"] for p in with_effects["configById"]["Plot!residual"]["paths"]]
    assert residual == [f"/diagnose/residuals.{a}_residual{s}_deg" for s in ("", "_corrected") for a in ("pitch", "yaw")]


def test_without_a_film_image_the_plots_fill_the_layout():
    layout = foxglove_layout(("/drogue/angles",), COLUMNS)
    check(layout)
    assert "Image!film" not in layout["configById"] and layout_topics(layout) == {"/drogue/angles", "/diagnose/residuals"}


def test_a_layout_foxglove_would_refuse_fails_the_check():
    layout = foxglove_layout(RUN_TOPICS, COLUMNS)
    layout["configById"]["Plot!pitch"]["legendDisplay"] = "beside"
    with pytest.raises(jsonschema.ValidationError):
        check(layout)
    layout = foxglove_layout(RUN_TOPICS, COLUMNS)
    layout["layout"] = {"direction": "row", "first": "Image!film", "second": "Plot!pitch"}
    with pytest.raises(AssertionError):  # panels configured but not placed
        check(layout)
