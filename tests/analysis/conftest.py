"""Runs the analysis tests share: the bundled sample film tracked, simulated from its start, and clicked."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from drogue import sync as sync_stage
from drogue.runfile import read_angle_series

SAMPLE = Path(__file__).resolve().parents[2] / "videos" / "pa1_sample.mov"
PA1_SYNC = sync_stage.resolve([sync_stage.parse_offset("BET=film+11:20:54.890")], 200.0)
SAMPLE_FILM_START_S = 1 * 3600 + 39 * 60 + 31.355  # the bundled sample's first frame: film 01:39:31.355


@pytest.fixture(scope="session")
def sample_runs(tmp_path_factory, camera, vehicle) -> dict[str, Path]:
    """The bundled sample tracked (complete, and cut by Ctrl-C at frame 150), a legacy simulation and a
    50-run Monte Carlo started from it, and manual clicks on every 10th frame (the truth plus 0.3 deg)."""
    from drogue import video
    from drogue.scenario import disperse, load_scenario, read_dispersions
    from drogue.simulate import monte_carlo, simulate, write_monte_carlo_run, write_sim_run
    from drogue.simulate.match import match_start
    from drogue.track import TrackOptions, track_film

    folder = tmp_path_factory.mktemp("sample_runs")
    options = TrackOptions(film_start_s=SAMPLE_FILM_START_S, image_every=50)
    run = folder / "pa1_sample.mcap"
    track_film(SAMPLE, run, camera, vehicle, PA1_SYNC, options, {"command_line": "test"})
    original = video.FilmReader.__iter__

    def interrupted(self):
        for frame in original(self):
            if frame.index == 150:
                raise KeyboardInterrupt
            yield frame

    cut = folder / "cut.mcap"
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(video.FilmReader, "__iter__", interrupted)
        with pytest.raises(KeyboardInterrupt):
            track_film(SAMPLE, cut, camera, vehicle, PA1_SYNC, options, {"command_line": "test"})
    measured = read_angle_series(run)
    scenario, match = match_start(load_scenario("pa1"), measured, "legacy")
    sim = folder / "sim.mcap"
    write_sim_run(sim, simulate(scenario, "legacy"), scenario, {"command_line": "test"}, {"match": match.as_dict()})
    dispersions = folder / "dispersions.yaml"
    dispersions.write_text("format: drogue.dispersions/1\nseed: 2\ndispersions:\n  chutes.0.cds_m2: {normal_fraction: 0.05}\n"
                           "  aero.cmq_factor: {uniform: [-0.5, 0.5]}\n")  # fmt: skip
    items, seed = read_dispersions(dispersions)
    mc = folder / "mc.mcap"
    write_monte_carlo_run(mc, monte_carlo(disperse(scenario, items, 50, seed), "legacy"), scenario, {"command_line": "test"})
    truth = pd.read_csv(SAMPLE.with_suffix(".truth.csv"))
    rng = np.random.default_rng(5)
    clicks = truth.iloc[::10]
    manual = folder / "manual.csv"
    pd.DataFrame({"time_s": clicks.bet_s, "pitch_deg": clicks.pitch_deg + rng.normal(0, 0.3, len(clicks)),
                  "yaw_deg": clicks.yaw_deg + rng.normal(0, 0.3, len(clicks))}).to_csv(manual, index=False)  # fmt: skip
    return {"run": run, "cut": cut, "sim": sim, "mc": mc, "manual": manual}
