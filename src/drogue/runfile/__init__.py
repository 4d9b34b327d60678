"""The storage stage: every stage writes and reads its run file through this package.

A run file is MCAP with JSON-encoded channels whose schemas are JSON Schema, so
Foxglove and any MCAP reader can open it:

* Foxglove's well-known schema names where one fits (``foxglove.CameraCalibration``,
  ``foxglove.CompressedImage``, ``foxglove.ImageAnnotations``), drogue's own
  (``drogue.*``) elsewhere;
* ``log_time`` is the sample's BET as nanoseconds since the Unix epoch on the test
  date, so Foxglove's timeline shows the test's real clock;
* a ``provenance`` metadata record (drogue version, command line, input file
  hashes, git commit when there is one), a ``time_base`` record (the test date),
  and a ``run_status`` record (``complete`` or ``partial`` with the reason);
* configs and calibration files as attachments.

Files are written under a temporary name and renamed into place when finished, so
a crash never leaves a truncated file under the final name; an exception inside
the writer still finishes the file, marked ``partial``, so work already done is
kept.

Modules: :mod:`~drogue.runfile.writer` (writing, atomically), :mod:`~drogue.runfile.reader`
(reading, checked; rewriting), :mod:`~drogue.runfile.provenance`, :mod:`~drogue.runfile.series`
(angle series and the interchange CSV), :mod:`~drogue.runfile.foxglove` (Foxglove's schemas and
message builders), :mod:`~drogue.runfile.integrity` (damaged and cut-off files: the scan, the
check, recovery). This package's face names what the other stages use.
"""

from drogue.runfile.canopy_series import (
    SIM_CANOPY_SCHEMA,
    canopy_series_from_table,
    canopy_series_if_readable,
    read_canopy_series,
    tracked_canopy_series,
)
from drogue.runfile.foxglove import (
    FOXGLOVE_SCHEMAS,
    camera_calibration_message,
    camera_from_calibration_message,
    compressed_image_message,
    decode_compressed_image,
)
from drogue.runfile.provenance import git_commit, provenance, sha256_file
from drogue.runfile.reader import (
    Attachments,
    Run,
    TopicInfo,
    attached_camera,
    attached_vehicle,
    read_run,
    rewrite_run,
    run_attachments,
    run_summary,
    vent_track,
)
from drogue.runfile.series import (
    ANGLES_SCHEMA,
    CANOPY_SCHEMA,
    angles_interchange_table,
    angles_schema,
    export_csv,
    read_angle_series,
    run_angle_series,
)
from drogue.runfile.writer import RunWriter, jsonable, kept_partial_path, partial_path

__all__ = [
    "ANGLES_SCHEMA",
    "CANOPY_SCHEMA",
    "FOXGLOVE_SCHEMAS",
    "Run",
    "RunWriter",
    "SIM_CANOPY_SCHEMA",
    "TopicInfo",
    "angles_interchange_table",
    "attached_camera",
    "attached_vehicle",
    "angles_schema",
    "camera_calibration_message",
    "canopy_series_from_table",
    "camera_from_calibration_message",
    "compressed_image_message",
    "decode_compressed_image",
    "export_csv",
    "git_commit",
    "jsonable",
    "kept_partial_path",
    "partial_path",
    "provenance",
    "read_angle_series",
    "read_canopy_series",
    "canopy_series_if_readable",
    "read_run",
    "run_attachments",
    "Attachments",
    "run_summary",
    "rewrite_run",
    "run_angle_series",
    "sha256_file",
    "tracked_canopy_series",
    "vent_track",
]
