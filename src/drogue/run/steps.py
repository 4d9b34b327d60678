"""The stages of ``drogue run``, each from the stage package that does the work (:mod:`~drogue.run.chain` orders them
and decides which run): its inputs as the manifest keys them, and what it writes."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import TYPE_CHECKING

from drogue.errors import DrogueError

if TYPE_CHECKING:
    from drogue.run.chain import _Stages


def track(stages: _Stages) -> None:
    """Both vents on every frame into ``<stem>.mcap`` (``drogue track``'s work for one film)."""
    r, c = stages.request, stages.checked
    inputs = {
        "film": stages.file(stages.film),
        "calib": stages.file(c.calib),
        "vehicle": stages.file(c.vehicle),
        "sync": list(c.sync),
        "sync_pairs": list(r.sync_pairs),
        "film_start": r.film_start,
        "fps": r.fps,
        "canopy": r.canopy,
    }

    def make() -> dict[str, Path]:
        from drogue.campaign.films import TrackRequest, plan_tracking, track_planned
        from drogue.timebase import parse_clock
        from drogue.tracking.options import TrackOptions

        options = TrackOptions(film_start_s=parse_clock(r.film_start), fps=r.fps, canopy=r.canopy)
        request = TrackRequest(
            (stages.film,), str(stages.folder), options, str(c.calib), str(c.vehicle), c.sync, r.sync_pairs, jobs=1, argv=tuple(sys.argv)
        )
        result = track_planned(plan_tracking(request), on_report=lambda item: stages.on_progress("frames", item[1], item[2])).results[0]
        if result.error:
            raise DrogueError(f"track: {result.error}")
        return {"run": Path(result.out)}

    stages.run("track", inputs, make)


def identify(stages: _Stages) -> None:
    """The scenario's free numbers and the start fitted to the record: ``identified.yaml`` and ``identification.json``."""
    from drogue.run.chain import free_keys  # the chain imports this module as it runs

    r, c = stages.request, stages.checked
    free = list(free_keys(r.free))
    inputs = {
        "run": stages.digest("track", "run"),
        "scenario": stages.file(c.scenario),
        "model": r.model,
        "free": free,
        "trajectory": stages.file(r.trajectory),
    }

    def make() -> dict[str, Path]:
        from drogue.identify.files import IdentifyRequest, identify_files, write_identification
        from drogue.scenario import write_scenario

        run = stages.output("track", "run")
        identified = identify_files(IdentifyRequest(run, str(c.scenario), tuple(free), r.model, (), r.trajectory))
        scenario_path, record_path = stages.folder / "identified.yaml", stages.folder / "identification.json"
        header = (
            f"drogue run: {identified.scenario.name} ({r.model} model) identified on {run.name} by output error; the fitted numbers' sources say so."
        )
        write_scenario(scenario_path, identified.fitted, header=header)
        write_identification(record_path, identified.identification)
        return {"scenario": scenario_path, "identification": record_path}

    stages.run("identify", inputs, make)


def simulate(stages: _Stages) -> None:
    """The scenario as given (its start matched on the record) and as identified, flown: ``sim_given.mcap``,
    ``sim_identified.mcap``."""
    r, c = stages.request, stages.checked
    inputs = {
        "run": stages.digest("track", "run"),
        "scenario": stages.file(c.scenario),
        "identified": stages.digest("identify", "scenario"),
        "model": r.model,
    }

    def make() -> dict[str, Path]:
        from drogue.simulate.flights import SimulateRequest, fly_planned, plan_flight

        run = stages.output("track", "run")
        given, identified = stages.folder / "sim_given.mcap", stages.folder / "sim_identified.mcap"
        fly_planned(plan_flight(SimulateRequest(str(c.scenario), given, r.model, match=run)))
        fly_planned(plan_flight(SimulateRequest(str(stages.output("identify", "scenario")), identified, r.model)))
        return {"given": given, "identified": identified}

    stages.run("simulate", inputs, make)


def diagnose(stages: _Stages) -> None:
    """What the identified model leaves and which effect causes it: ``diagnosis.mcap``."""
    r = stages.request
    inputs = {
        "run": stages.digest("track", "run"),
        "identified": stages.digest("identify", "scenario"),
        "model": r.model,
        "trajectory": stages.file(r.trajectory),
        "effects": None if r.effects is None else sorted(r.effects),
    }

    def make() -> dict[str, Path]:
        from drogue.diagnose import write_diagnosis
        from drogue.diagnose.files import DiagnoseRequest, diagnose_files
        from drogue.runfile import provenance

        run, scenario = stages.output("track", "run"), stages.output("identify", "scenario")
        request = DiagnoseRequest(
            run, None, str(scenario), r.model, trajectory=r.trajectory, candidates=r.effects, jobs=r.jobs, keep_start=True
        )  # the identified start, fitted over the whole record, not one matched again on its first half second
        diagnosed = diagnose_files(request, lambda done, total: stages.on_progress("sets", done, total))
        path = stages.folder / "diagnosis.mcap"
        write_diagnosis(path, diagnosed.diagnosis, provenance(inputs=diagnosed.inputs))
        return {"diagnosis": path}, diagnosed.diagnosis.verdict.split(". ")[0].rstrip(".") + "."

    stages.run("diagnose", inputs, make)


def report(stages: _Stages) -> None:
    """The report of the tracked run with both flights, the manual clicks and references given, the identification
    and the diagnosis: ``report/``."""
    r = stages.request
    inputs = {
        "run": stages.digest("track", "run"),
        "sims": [stages.digest("simulate", "given"), stages.digest("simulate", "identified")],
        "identification": stages.digest("identify", "identification"),
        "diagnosis": stages.digest("diagnose", "diagnosis"),
        "manual": stages.file(r.manual),
        "references": [stages.file(p) for p in r.references],
    }

    def make() -> dict[str, Path]:
        from drogue.diagnose import read_diagnosis
        from drogue.identify import read_identification
        from drogue.report import build_report, write_report

        built = build_report(
            stages.output("track", "run"),
            sims=[stages.output("simulate", "given"), stages.output("simulate", "identified")],
            manual=r.manual,
            references=list(r.references),
            diagnosis=read_diagnosis(stages.output("diagnose", "diagnosis")),
            identification=read_identification(stages.output("identify", "identification")),
        )
        folder = stages.folder / "report"
        written = write_report(built, folder)
        return {str(Path(f).relative_to(folder)): Path(f) for kind in written.values() for f in kind}  # every file, by its place

    stages.run("report", inputs, make)


def layout(stages: _Stages) -> None:
    """A Foxglove layout of the tracked run and its diagnosis, opened together: ``foxglove_layout.json``."""
    inputs = {"run": stages.digest("track", "run"), "diagnosis": stages.digest("diagnose", "diagnosis")}

    def make() -> dict[str, Path]:
        from drogue.run.layout import LAYOUT_NAME, write_foxglove_layout

        path = stages.folder / LAYOUT_NAME
        return {"layout": write_foxglove_layout(path, stages.output("track", "run"), stages.output("diagnose", "diagnosis"))}

    stages.run("layout", inputs, make)


def video(stages: _Stages) -> None:
    """The film with the tracks drawn: ``<stem>.annotated.mp4``."""
    inputs = {"run": stages.digest("track", "run"), "film": stages.file(stages.film)}

    def make() -> dict[str, Path]:
        from drogue.report.overlay import write_overlay_video
        from drogue.runfile import read_run

        run = read_run(stages.output("track", "run"))
        path = stages.folder / f"{Path(stages.film).stem}.annotated.mp4"
        write_overlay_video(run, Path(stages.film), path, run.camera(), False, 0.5, None)
        return {"video": path}

    stages.run("video", inputs, make)
