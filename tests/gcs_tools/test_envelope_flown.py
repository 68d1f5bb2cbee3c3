"""Issue 11 item 3: the predicted envelope against flown hovers (`tri-gcs envelope --fly`). Inside the
predicted envelope ftc_relaxed holds a 10 m hover within 2 m for 30 s after the servo sticks and lands; beyond
the gyro range it is lost — and then the failure detector cuts the motors: no worse than an idle descent."""
import json
import math

import pytest

from gcs_tools.envelope import HOLD_GOAL_M, fly_angle, write_envelope
from sim.relaxed_hover import relaxed_hover
from autopilot.control import load_profile

FREE_FALL_FROM_10_M = math.sqrt(2 * 9.80665 * 10.0)


@pytest.mark.parametrize("stuck_deg", [-14.0, 2.0])
def test_at_the_edges_of_the_predicted_envelope_it_holds_and_lands(stuck_deg):
    flown = fly_angle(stuck_deg)
    predicted = relaxed_hover(load_profile("tri1").airframe, stuck_deg)
    assert predicted.flyable
    assert flown.held and flown.hold_error_max_m <= HOLD_GOAL_M, flown.what_happened
    assert flown.touchdown_m_s <= 1.0
    assert flown.spin_rad_s == pytest.approx(predicted.spin_rad_s, rel=0.1)  # the spin the envelope predicts


def test_beyond_the_gyro_range_it_is_lost_but_the_motors_are_cut_rather_than_flipping_under_power():
    flown = fly_angle(6.0)
    assert not relaxed_hover(load_profile("tri1").airframe, 6.0).flyable
    assert not flown.held and "failure detector cut the motors" in flown.what_happened
    assert flown.touchdown_m_s is None or flown.touchdown_m_s <= FREE_FALL_FROM_10_M + 1.0


def test_the_report_sets_prediction_and_flight_side_by_side(tmp_path):
    result = write_envelope("tri1", tmp_path, [-2.0, 6.0], fly=True, workers=2)
    rows = {r["stuck_deg"]: r for r in result["rows"]}
    assert rows[-2.0]["flyable"] and rows[-2.0]["flown"]["held"]
    assert not rows[6.0]["flyable"] and not rows[6.0]["flown"]["held"]
    assert result["prediction_held"] is True
    assert json.loads((tmp_path / "envelope.json").read_text())["prediction_held"] is True
    text = (tmp_path / "envelope.md").read_text()
    assert "## Predicted against flown" in text and "The prediction held at **2 of 2** angles" in text
    assert (tmp_path / "envelope.png").stat().st_size > 0
