"""``drogue verify``: manual clicks on sampled frames, in the browser, checked against the tracker."""

from __future__ import annotations

import sys
from pathlib import Path

import click

from drogue.cli.common import DrogueError, cli, console, print_json


def _agreement_lines(results: dict) -> list[str]:
    lines = []
    for a in results["agreement"]:
        if not a["samples"]:
            lines.append(f"{a['chute']} {a['axis']}: no frame with both a click and a tracked vent")
            continue
        low, high = a["limits_of_agreement_deg"]
        lines.append(
            f"{a['chute']} {a['axis']}: manual - tracker bias {a['bias_deg']:+.3f} deg, RMS {a['rms_deg']:.3f}, max {a['max_deg']:.3f}, "
            f"limits of agreement {low:+.3f}..{high:+.3f} deg ({a['samples']} frames)"
        )
    for a in results["methods_difference"]:
        if not a["samples"]:
            lines.append(f"paper's method, effective {a['axis']}: no frame with both chutes' rims clicked (it needs the canopy's diameter)")
            continue
        lines.append(
            f"paper's method - camera model, effective {a['axis']}: bias {a['bias_deg']:+.3f} deg, RMS {a['rms_deg']:.3f} deg "
            f"({a['samples']} frames with rim points)"
        )
    return lines


@cli.command("verify")
@click.argument("film", type=click.Path(path_type=Path))
@click.option("--run", "run_path", required=True, type=click.Path(path_type=Path), help="The run file tracked from FILM.")
@click.option("--every", type=int, default=10, show_default=True, help="Click every Nth frame (the paper clicked every 10th).")
@click.option("--port", type=int, default=0, help="The server's port on 127.0.0.1 [default: a free one].")
@click.option("--open", "open_browser", is_flag=True, help="Open the page in the default browser.")
@click.option(
    "--clicks",
    "clicks_csv",
    type=click.Path(path_type=Path),
    default=None,
    help="Import clicks made elsewhere (frame, chute, u_px, v_px[, kind, view]) instead of serving the page.",
)
@click.option("--start", "start_mode", is_flag=True, help="Ask for the two vents on the first frame and print the --init for `track`.")
@click.option(
    "--fix",
    "fix_mode",
    is_flag=True,
    help="Correct the track by hand instead: any frame with the tracker's points and status, drag a vent to where it is; "
    "the marks are saved for `track --marks`, and the page re-tracks the run from them.",
)
@click.option(
    "--marks",
    "marks_file",
    type=click.Path(path_type=Path),
    default=None,
    help="With --fix: the marks file [default: <run stem>.marks.csv beside the run].",
)
@click.option("--calib", "calib_file", type=click.Path(path_type=Path), default=None, help="The calibration [default: the one attached to the run].")
@click.option(
    "--vehicle", "vehicle_file", type=click.Path(path_type=Path), default=None, help="The vehicle file [default: the one attached to the run]."
)
@click.option("--json", "as_json", is_flag=True, help="Print the agreement as JSON (with --clicks).")
def verify_command(
    film: Path,
    run_path: Path,
    every: int,
    port: int,
    open_browser: bool,
    clicks_csv: Path | None,
    start_mode: bool,
    fix_mode: bool,
    marks_file: Path | None,
    calib_file: Path | None,
    vehicle_file: Path | None,
    as_json: bool,
) -> None:
    """Click the drogue vents on every Nth frame of FILM, blind to the tracker, and measure the tracker against the clicks."""
    from drogue.calibration import load_camera
    from drogue.runfile import run_attachments
    from drogue.vehicle import load_vehicle
    from drogue.verify.review import Review

    _check_tracked(run_path)
    attached_camera, attached_vehicle = run_attachments(run_path) if calib_file is None or vehicle_file is None else (None, None)
    camera = load_camera(calib_file) if calib_file else attached_camera
    if camera is None:
        raise DrogueError(f"{run_path}: no calibration attached; give --calib")
    vehicle = load_vehicle(vehicle_file) if vehicle_file else attached_vehicle or load_vehicle()
    if fix_mode:
        from drogue.verify.fix import FixSession

        if clicks_csv is not None or start_mode:
            raise DrogueError("--fix corrects the track on the page: not with --clicks or --start")
        _serve(FixSession(film, run_path, camera, vehicle, marks_file), port, open_browser, "fix")
        return
    if marks_file is not None:
        raise DrogueError("--marks is for --fix (the marks a correction saves)")
    review = Review(film, run_path, camera, vehicle, every=every, frames=[0] if start_mode else None)
    if clicks_csv is not None:
        count = review.import_csv(clicks_csv)
        results = review.write_manual_topics()
        if as_json:
            print_json({k: v for k, v in results.items() if k not in ("series", "table")} | {"imported": count, "run": str(run_path)})
            return
        console.print(f"imported {count} clicks from {clicks_csv} into {review.journal.path}; manual topics written into {run_path}")
        for line in _agreement_lines(results):
            console.print(line)
        return
    _serve(review, port, open_browser, "start" if start_mode else "review")


def _check_tracked(run_path: Path) -> None:
    """The run is a tracked one: a simulation, a truth or a Monte Carlo has no film to click."""
    from drogue.runfile import read_run

    if not run_path.is_file():
        raise DrogueError(f"--run {run_path}: run file not found")
    if run_path.suffix.lower() != ".mcap":
        raise DrogueError(f"--run {run_path}: not a run file (.mcap): give the run file `track` wrote from the film")
    metadata = read_run(run_path).metadata
    if "tracking" in metadata:
        return
    what = "a simulated run" if "simulation" in metadata else "a synthetic film's truth" if "synth" in metadata else "not a tracked run"
    raise DrogueError(f"--run {run_path}: {what}, not a tracked one: verify checks a track against its film (give the run file `track` wrote)")


def _serve(review, port: int, open_browser: bool, mode: str) -> None:
    import webbrowser

    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn

    from drogue.verify.server import make_server, refusals_text, server_url
    from drogue.verify.session import SessionLock

    def started(view: dict) -> None:
        vents = [view["chutes"][c]["vent"] for c in review.chutes]
        text = " ".join(f"--init {v['u_px']:.2f},{v['v_px']:.2f}" for v in vents)
        target = review.film.with_name(review.film.name + ".init")
        target.write_text(text + "\n")
        click.echo(f"start: track {review.film} {text}   (saved in {target})", err=False)

    import signal

    def stop(signum, frame) -> None:  # SIGTERM ends a session as Ctrl-C does
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, stop)
    server = make_server(review, port, mode, started, argv=[Path(sys.argv[0]).name, *sys.argv[1:]])
    url = server_url(server)
    lock = SessionLock(review.run_path.with_name(review.run_path.name + ".verify.lock"))
    try:
        lock.acquire(url)  # before the decoding: a second server is refused at once
    except DrogueError:
        server.server_close()
        raise
    try:
        if mode == "fix":  # frames decoded when the page asks for them
            stretches = len(review.stretches)
            click.echo(
                f"verify: {url}  (correcting {review.run_path} on {len(review.frames)} frames of {review.film}: {stretches} "
                f"stretch{'es' * (stretches != 1)} to look at; marks saved in {review.marks_path}; Ctrl-C to stop)",
                err=False,
            )
        else:
            with Progress(
                TextColumn("decoding the sampled frames"), BarColumn(), MofNCompleteColumn(), transient=True, console=Console(stderr=True)
            ) as bar:
                task = bar.add_task("frames", total=len(review.frames))
                review.decode(lambda done, total: bar.update(task, completed=done))
            click.echo(
                f"verify: {url}  ({len(review.frames)} frames of {review.film}; clicks journaled in {review.journal.path}; "
                f"resuming at frame {review.resume_frame()}; Ctrl-C to stop)",
                err=False,
            )
        if open_browser:
            webbrowser.open(url)
        server.serve_forever()
    except KeyboardInterrupt:  # Ctrl-C, or SIGTERM
        _stopped(review, mode)
    finally:
        if server.refusals:
            click.echo(refusals_text(server.refusals), err=True)
        server.server_close()
        lock.release()


def _stopped(review, mode: str) -> None:
    """What a session stopped by Ctrl-C leaves: the marks said, the clicks written into the run file if there are any
    (asked first, no by default, when frames are still unmarked)."""
    if mode == "fix":
        click.echo(f"verify: stopped; {review.marked_count()} marks in {review.marks_path} (`track --marks` re-tracks from them)")
        return
    click.echo(f"verify: stopped; every click is in {review.journal.path}")
    if mode == "start":
        return
    marked, sampled = review.marked_count()
    if review.clicked_frames() == 0:
        click.echo("verify: no vent clicked; nothing written into the run file")
        return
    click.echo(f"verify: {marked} of {sampled} frames marked")
    if marked < sampled and sys.stdin.isatty() and not click.confirm("write them into the run file's manual topics now?", default=False):
        click.echo(f"verify: not written; `drogue verify ... --run {review.run_path}` resumes from the journal")
        return
    try:  # the end of a session: the clicks into the run file's manual topics
        results = review.write_manual_topics()
        click.echo(f"verify: manual topics written into {review.run_path}")
        for line in _agreement_lines(results):
            click.echo(f"  {line}")
    except DrogueError as exc:
        click.echo(f"verify: the manual topics were not written: {exc}", err=True)
