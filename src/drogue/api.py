"""The curated front door: what an analyst scripting drogue needs, in one import.

    from drogue import api
    camera = api.load_camera()                      # the shipped PA-1 camera
    pitch_deg, yaw_deg = api.pixels_to_angles(camera, [[1205.0, 480.0]])
    run = api.read_run("run.mcap"); angles = run.frame("/drogue/angles")
    flight = api.simulate(api.load_scenario("pa1"), "legacy")   # the same angles, simulated
"""

from drogue.angles import angles_to_direction, direction_to_angles, effective_direction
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
from drogue.errors import DrogueError
from drogue.runfile import RunWriter, export_csv, provenance, read_run
from drogue.scenario import Scenario, disperse, load_scenario, read_dispersions
from drogue.simulate import MODELS, MonteCarloResult, SimResult, monte_carlo, oscillation_period_and_damping, simulate

__all__ = [
    "Camera", "Mounting", "DrogueError",
    "load_camera", "read_camera_file", "default_camera_path", "read_radial_curve", "fit_radial_curve",
    "calibrate_checkerboard",
    "project_camera_points", "project_body_points", "undistort_pixels", "pixels_to_camera_rays",
    "pixels_to_angles", "angles_to_pixels", "undistort_frame", "max_border_distortion_px",
    "direction_to_angles", "angles_to_direction", "effective_direction",
    "RunWriter", "read_run", "export_csv", "provenance",
    "Scenario", "load_scenario", "read_dispersions", "disperse",
    "MODELS", "SimResult", "MonteCarloResult", "simulate", "monte_carlo", "oscillation_period_and_damping",
]  # fmt: skip
