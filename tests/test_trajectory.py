"""The best-estimated trajectory file: read, checked, interpolated; and the start it pins in an identification."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from drogue.errors import DrogueError
from drogue.trajectory import read_trajectory


def _write(tmp_path, text: str):
    path = tmp_path / "bet.csv"
    path.write_text(text)
    return path


def test_a_trajectory_reads_in_seconds_or_clock_time_and_interpolates(tmp_path):
    rows = "altitude_m,velocity_east_m_s,velocity_north_m_s,velocity_up_m_s,note\n"
    seconds = _write(tmp_path, "time_s," + rows + "46826.0,2700,0,45,-50,a\n46827.0,2650,1,44,-48,b\n")
    t = read_trajectory(seconds)
    altitude, velocity = t.at(46826.25)
    assert altitude == pytest.approx(2687.5) and velocity == pytest.approx((0.25, 44.75, -49.5))
    clock = _write(tmp_path, "bet," + rows + "13:00:26.000,2700,0,45,-50,a\n13:00:27.000,2650,1,44,-48,b\n")
    assert np.allclose(read_trajectory(clock).bet_s, t.bet_s)
    with pytest.raises(DrogueError, match=r"bet.csv: covers BET 13:00:26.000..13:00:27.000, not 13:00:28.000"):
        t.at(46828.0)


@pytest.mark.parametrize(
    "text, message",
    [
        ("time_s,altitude_m,velocity_east_m_s\n1,2,3\n2,3,4\n", "column\\(s\\) missing: velocity_north_m_s, velocity_up_m_s"),
        ("altitude_m,velocity_east_m_s,velocity_north_m_s,velocity_up_m_s\n1,2,3,4\n", "missing: time_s \\(or bet\\)"),
        ("time_s,altitude_m,velocity_east_m_s,velocity_north_m_s,velocity_up_m_s\n1,2,3,4,5\n2,x,3,4,5\n", "row 3: altitude_m is not a number"),
        ("time_s,altitude_m,velocity_east_m_s,velocity_north_m_s,velocity_up_m_s\n1,2,3,4,5\n1,2,3,4,5\n", "row 3: BET must increase"),
        ("bet,altitude_m,velocity_east_m_s,velocity_north_m_s,velocity_up_m_s\nnoon,2,3,4,5\n13:00:00,2,3,4,5\n", "column bet"),
    ],
)
def test_a_bad_trajectory_is_a_one_line_error_naming_the_file_and_the_row(tmp_path, text, message):
    with pytest.raises(DrogueError, match=message) as info:
        read_trajectory(_write(tmp_path, text))
    assert "bet.csv" in str(info.value) and "\n" not in str(info.value)
    with pytest.raises(DrogueError, match="trajectory file not found"):
        read_trajectory(tmp_path / "none.csv")


def test_an_identification_takes_the_starts_altitude_and_velocity_from_the_trajectory(tmp_path):
    from drogue.angles import AngleSeries
    from drogue.identify import identify
    from drogue.scenario import load_scenario
    from drogue.simulate import simulate

    start = ["initial.bet=13:00:26.245", "integration.duration_s=2.0"]
    flown = simulate(load_scenario("pa1", start + ["initial.velocity_m_s=[3.0, 52.0, -41.0]", "initial.altitude_m=2550.0"]), "legacy")
    bet = pd.DataFrame(
        {
            "time_s": flown.bet_s,
            "altitude_m": flown.position_m[2],
            "velocity_east_m_s": flown.velocity_m_s[0],
            "velocity_north_m_s": flown.velocity_m_s[1],
            "velocity_up_m_s": flown.velocity_m_s[2],
        }
    )
    bet.to_csv(tmp_path / "bet.csv", index=False)
    t = flown.bet_s[::20]
    record = AngleSeries(
        t, np.zeros((0, t.size)), np.zeros((0, t.size)), (), "table", flown.effective_pitch_deg[::20], flown.effective_yaw_deg[::20], "tracked"
    )
    fitted, result = identify(load_scenario("pa1", start), record, [], trajectory=read_trajectory(tmp_path / "bet.csv"))
    assert fitted.raw["initial"]["altitude_m"] == pytest.approx(2550.0, abs=0.5)
    assert fitted.raw["initial"]["velocity_m_s"] == pytest.approx([3.0, 52.0, -41.0], abs=0.05)
    assert result.residual_rms_deg["pitch"] < 0.05 and result.residual_rms_deg["yaw"] < 0.05
