"""The curated front door: what an analyst scripting drogue needs, in one import.

The whole pipeline on the bundled sample film, from the repository's root (each stage
returns its own type; the analysis stages take an :class:`AngleSeries`, which
``.series()`` gives of a tracked or simulated result and :func:`read_angle_series`
reads from any run file or interchange CSV):

>>> from drogue import api
>>> camera, vehicle = api.load_camera(), api.load_vehicle()           # the shipped PA-1 files
>>> sync = api.resolve_sync([api.parse_offset("BET=film+11:20:54.890")], fps=200.0)
>>> options = api.TrackOptions(film_start_s=api.parse_clock("01:39:31.355"), image_every=100)
>>> track, angles = api.track_film("videos/pa1_sample.mov", "out/api_sample.mcap", camera, vehicle, sync, options)
>>> tracked = angles.series("out/api_sample.mcap")
>>> api.format_clock(tracked.bet_s[0]), tracked.bet_s.size == track.frame.size  # a sample every frame
('13:00:26.245', True)
>>> scenario, match = api.match_start(api.load_scenario("pa1"), tracked)   # the simulator started from the film
>>> flight = api.simulate(scenario, "legacy")
>>> comparison = api.compare(tracked, flight.series())  # tracked(t) = simulated(t - lag) + bias, per axis
>>> sorted(comparison.axes), comparison.overlap_samples == tracked.bet_s.size
(['pitch', 'yaw'], True)
>>> bool(abs(comparison.axes["pitch"].lag_s) < comparison.max_lag_s)
True
>>> diagnosis = api.diagnose(tracked, flight.series(), camera=camera, vehicle=vehicle)  # which effect, on withheld data
>>> diagnosis.side in ("measurement", "dynamics", "both", "none") and bool(diagnosis.verdict)
True
>>> api.write_sim_run("out/api_sim.mcap", flight, scenario, api.provenance())
>>> report = api.build_report("out/api_sample.mcap", sims=["out/api_sim.mcap"])
>>> written = api.write_report(report, "out/api_report")
>>> written["html"]
['out/api_report/report.html']

The same chain in one call, each stage into the film's folder and reused while its inputs are unchanged
(``drogue run``; docs/run.md): ``api.run_films(api.RunRequest(films=("videos/pa1_sample.mov",)))``.

Lower down, the camera model alone:

>>> pitch_deg, yaw_deg = api.pixels_to_angles(camera, [[1205.0, 480.0]])
"""

from drogue.angles import AngleSeries, CanopySeries, angles_to_direction, direction_to_angles, effective_direction
from drogue.calibration import (
    calibrate_checkerboard,
    default_camera_path,
    fit_radial_curve,
    load_camera,
    read_camera_file,
    read_radial_curve,
)
from drogue.camera import (
    Camera,
    Mounting,
    angles_to_pixels,
    max_border_distortion_px,
    pixels_to_angles,
    pixels_to_camera_rays,
    project_body_points,
    project_camera_points,
    undistort_frame,
    undistort_pixels,
)
from drogue.campaign.blind_diagnosis import run_benchmark
from drogue.compare import AxisAlignment, Comparison, compare, compare_canopies, write_comparison
from drogue.diagnose import (
    EFFECTS,
    Diagnosis,
    Effect,
    EffectFit,
    StoredDiagnosis,
    diagnose,
    diagnose_against_scenario,
    read_diagnosis,
    write_diagnosis,
)
from drogue.errors import DrogueError, StageOrderError
from drogue.identify import Identification, identify, read_identification, write_identification
from drogue.report import Report, build_report, write_report
from drogue.run import FilmRun, Manifest, RunRequest, read_manifest, run_film, run_films
from drogue.runfile import RunWriter, export_csv, provenance, read_angle_series, read_canopy_series, read_run
from drogue.scenario import Scenario, disperse, load_scenario, read_dispersions, write_scenario
from drogue.signal import Oscillation, fit_oscillation
from drogue.simulate import (
    MODELS,
    MonteCarloResult,
    SimResult,
    monte_carlo,
    oscillation_period_and_damping,
    simulate,
    write_monte_carlo_run,
    write_sim_run,
)
from drogue.simulate.match import StartMatch, match_start
from drogue.sync import Sync, parse_offset, parse_pair
from drogue.sync import resolve as resolve_sync
from drogue.timebase import format_clock, parse_clock
from drogue.tracking.attach_angles import TrackedAngles
from drogue.tracking.correction.correct import Correction, MarkReport
from drogue.tracking.correction.marks import Mark, read_marks, write_marks
from drogue.tracking.correction.retrack import CorrectedRun, track_with_marks
from drogue.tracking.pipeline import TrackOptions, track_film
from drogue.tracking.results import FilmTrack
from drogue.vehicle import Vehicle, load_vehicle
from drogue.verify.review import Review

__all__ = [
    "Camera",
    "Mounting",
    "DrogueError",
    "StageOrderError",
    "load_camera",
    "read_camera_file",
    "default_camera_path",
    "read_radial_curve",
    "fit_radial_curve",
    "calibrate_checkerboard",
    "project_camera_points",
    "project_body_points",
    "undistort_pixels",
    "pixels_to_camera_rays",
    "pixels_to_angles",
    "angles_to_pixels",
    "undistort_frame",
    "max_border_distortion_px",
    "direction_to_angles",
    "angles_to_direction",
    "effective_direction",
    "Vehicle",
    "load_vehicle",
    "Sync",
    "parse_offset",
    "parse_pair",
    "resolve_sync",
    "parse_clock",
    "format_clock",
    "TrackOptions",
    "FilmTrack",
    "TrackedAngles",
    "track_film",
    "Mark",
    "read_marks",
    "write_marks",
    "track_with_marks",
    "CorrectedRun",
    "Correction",
    "MarkReport",
    "AngleSeries",
    "read_angle_series",
    "CanopySeries",
    "read_canopy_series",
    "RunWriter",
    "read_run",
    "export_csv",
    "provenance",
    "Scenario",
    "load_scenario",
    "read_dispersions",
    "disperse",
    "write_scenario",
    "MODELS",
    "SimResult",
    "MonteCarloResult",
    "simulate",
    "monte_carlo",
    "write_sim_run",
    "write_monte_carlo_run",
    "StartMatch",
    "match_start",
    "Identification",
    "identify",
    "write_identification",
    "read_identification",
    "Oscillation",
    "fit_oscillation",
    "oscillation_period_and_damping",
    "AxisAlignment",
    "Comparison",
    "compare",
    "compare_canopies",
    "write_comparison",
    "Report",
    "build_report",
    "write_report",
    "EFFECTS",
    "Effect",
    "EffectFit",
    "Diagnosis",
    "diagnose",
    "diagnose_against_scenario",
    "write_diagnosis",
    "read_diagnosis",
    "StoredDiagnosis",
    "RunRequest",
    "FilmRun",
    "run_film",
    "run_films",
    "Manifest",
    "read_manifest",
    "run_benchmark",
    "Review",
]
