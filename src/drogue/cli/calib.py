"""``drogue calib``: inspect, fit from a lens curve, calibrate from checkerboards."""

from __future__ import annotations

from pathlib import Path

import click
from rich.table import Table

from drogue.cli.common import DrogueError, Group, cli, command_line, console, print_json


@cli.group(cls=Group)
def calib() -> None:
    """Camera calibration files: inspect, fit from a lens curve, calibrate from checkerboards."""


@calib.command("info")
@click.argument("file", type=click.Path(path_type=Path))
@click.option("--json", "as_json", is_flag=True, help="Print the numbers as JSON.")
def calib_info(file: Path, as_json: bool) -> None:
    """Show a calibration FILE: intrinsics, distortion, mounting, border distortion."""
    from drogue.calibration import camera_summary, read_camera_file

    summary = camera_summary(read_camera_file(file))
    if as_json:
        print_json(summary)
        return
    table = Table(title=f"{file}  {summary['name']}", show_header=False)
    for key in ("width", "height", "fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3", "lens_focal_length_mm"):
        table.add_row(key, f"{summary[key]}")
    table.add_row("max_border_distortion_px", f"{summary['max_border_distortion_px']:.2f}")
    mounting = summary["mounting"]
    if mounting:
        table.add_row("R_body_from_camera", "\n".join(" ".join(f"{v:+.6f}" for v in row) for row in mounting["R_body_from_camera"]))
        table.add_row("camera_position_body_m", " ".join(f"{v:+.3f}" for v in mounting["camera_position_body_m"]))
    else:
        table.add_row("mounting", "none (needed before tracking)")
    console.print(table)


@calib.command("fit-curve")
@click.argument("curve", type=click.Path(path_type=Path))
@click.option("--out", "out", required=True, type=click.Path(path_type=Path), help="Calibration file to write.")
@click.option(
    "--base",
    type=click.Path(path_type=Path),
    default=None,
    help="Calibration whose image size, intrinsics, lens focal length and mounting are kept [default: the shipped PA-1 camera].",
)
@click.option("--json", "as_json", is_flag=True, help="Print the fit as JSON.")
def calib_fit_curve(curve: Path, out: Path, base: Path | None, as_json: bool) -> None:
    """Fit k1, k2, k3 to a radial distortion CURVE (CSV: radius_mm, displacement_mm)."""
    from dataclasses import replace

    from drogue.calibration import (
        camera_file_dict,
        check_distortion_invertible,
        default_camera_path,
        fit_radial_curve,
        read_camera_file,
        read_radial_curve,
        write_yaml_atomic,
    )
    from drogue.camera import max_border_distortion_px
    from drogue.runfile import sha256_file

    base_file = read_camera_file(base or default_camera_path())
    if base_file.lens_focal_length_mm is None:
        raise DrogueError(f"{base_file.path}: field 'intrinsics.lens_focal_length_mm' is needed to read a curve in mm")
    radial = read_radial_curve(curve)
    fit = fit_radial_curve(radial, base_file.lens_focal_length_mm, base_file.camera.fx_px)
    camera = replace(base_file.camera, k1=fit.k1, k2=fit.k2, p1=0.0, p2=0.0, k3=fit.k3, source=str(out))
    check_distortion_invertible(camera, f"fit of {curve}")
    fit_record = {
        "curve": curve.name,
        "curve_sha256": sha256_file(curve),
        "points": fit.points,
        "rms_residual_px": round(fit.rms_residual_px, 4),
        "max_residual_px": round(fit.max_residual_px, 4),
    }
    data = camera_file_dict(
        camera,
        lens_focal_length_mm=base_file.lens_focal_length_mm,
        distortion_source=f"k1, k2, k3 fitted to the radial curve {curve.name} by `drogue calib fit-curve`; p1 = p2 = 0",
        distortion_fit=fit_record,
        mounting_source=base_file.mounting_source,
        frame_rate_fps=base_file.frame_rate_fps,
        frame_rate_source=base_file.frame_rate_source,
        notes=base_file.notes,
    )
    write_yaml_atomic(out, data, header=f"drogue camera calibration, written by: {command_line()}")
    result = {
        **fit_record,
        "k1": fit.k1,
        "k2": fit.k2,
        "k3": fit.k3,
        "out": str(out),
        "max_border_distortion_px": round(max_border_distortion_px(camera), 3),
    }
    if as_json:
        print_json(result)
    else:
        console.print(
            f"fitted {fit.points} points of {curve}: k1={fit.k1:.6g} k2={fit.k2:.6g} k3={fit.k3:.6g}; "
            f"residual RMS {fit.rms_residual_px:.4f} px, max {fit.max_residual_px:.4f} px; "
            f"border distortion {result['max_border_distortion_px']:.2f} px -> {out}"
        )


@calib.command("checkerboard")
@click.argument("images", nargs=-1, required=True, type=click.Path(path_type=Path))
@click.option("--pattern", required=True, help="Inner corners as COLSxROWS, e.g. 9x6.")
@click.option("--square-mm", required=True, type=float, help="Side of one square, mm.")
@click.option("--out", "out", required=True, type=click.Path(path_type=Path), help="Calibration file to write.")
@click.option(
    "--mounting-from",
    type=click.Path(path_type=Path),
    default=None,
    help="Copy the mounting (camera pose on the capsule) from this calibration file.",
)
@click.option("--name", default="", help="Label for the camera.")
@click.option("--json", "as_json", is_flag=True, help="Print the result as JSON.")
def calib_checkerboard(
    images: tuple[Path, ...], pattern: str, square_mm: float, out: Path, mounting_from: Path | None, name: str, as_json: bool
) -> None:
    """Calibrate a camera from checkerboard IMAGES (cv2.calibrateCamera)."""
    from dataclasses import replace

    from drogue.calibration import (
        calibrate_checkerboard,
        camera_file_dict,
        check_distortion_invertible,
        parse_pattern,
        read_camera_file,
        write_yaml_atomic,
    )
    from drogue.camera import max_border_distortion_px

    result = calibrate_checkerboard(images, parse_pattern(pattern), square_mm, name=name)
    camera = replace(result.camera, source=str(out))
    mounting_source, donor = "", None
    if mounting_from is not None:
        donor = read_camera_file(mounting_from)
        camera = replace(camera, mounting=donor.camera.mounting)
        mounting_source = f"copied from {mounting_from}: {donor.mounting_source}"
    check_distortion_invertible(camera, f"checkerboard calibration of {len(result.used_images)} images")
    data = camera_file_dict(
        camera,
        distortion_source=f"cv2.calibrateCamera on {len(result.used_images)} checkerboard images "
        f"({pattern}, {square_mm} mm), RMS reprojection {result.rms_reprojection_px:.3f} px",
        mounting_source=mounting_source,
        frame_rate_fps=donor.frame_rate_fps if donor else None,
        frame_rate_source=f"copied from {mounting_from}: {donor.frame_rate_source}" if donor and donor.frame_rate_fps else "",
    )
    write_yaml_atomic(out, data, header=f"drogue camera calibration, written by: {command_line()}")
    summary = {
        "out": str(out),
        "rms_reprojection_px": result.rms_reprojection_px,
        "used_images": len(result.used_images),
        "skipped_images": result.skipped_images,
        "fx": camera.fx_px,
        "fy": camera.fy_px,
        "cx": camera.cx_px,
        "cy": camera.cy_px,
        "k1": camera.k1,
        "k2": camera.k2,
        "p1": camera.p1,
        "p2": camera.p2,
        "k3": camera.k3,
        "max_border_distortion_px": round(max_border_distortion_px(camera), 3),
    }
    if as_json:
        print_json(summary)
        return
    for skipped in result.skipped_images:
        click.echo(f"warning: {skipped}: checkerboard {pattern} not found, image skipped", err=True)
    console.print(
        f"calibrated from {len(result.used_images)} images: fx={camera.fx_px:.2f} fy={camera.fy_px:.2f} "
        f"cx={camera.cx_px:.2f} cy={camera.cy_px:.2f} k1={camera.k1:.5f} k2={camera.k2:.5f}; "
        f"RMS reprojection {result.rms_reprojection_px:.3f} px -> {out}"
    )
    if camera.mounting is None:
        click.echo(f"note: {out} has no mounting; add it (or use --mounting-from) before tracking", err=True)
