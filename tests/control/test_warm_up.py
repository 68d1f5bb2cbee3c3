"""The control warm-up leaves no compile for a flight's first steps (a real-time 500 Hz loop would miss its
deadline)."""
from tests.kernels import script_output

SCRIPT = """
import json
from autopilot.control import warm_up
from autopilot.control.position import POSITION_STEP, SAFE_SETPOINT
from autopilot.control.trajectory import AT_LEG_END, DESCENT_SPEED, TRAJECTORY_STEP, YAW_TURN
from autopilot.flight_stack import FEED_FORWARD
kernels = (POSITION_STEP, TRAJECTORY_STEP, YAW_TURN, DESCENT_SPEED, AT_LEG_END, FEED_FORWARD)
before = {k.kernel.__name__: len(k.kernel.signatures) for k in kernels}
warm_up()
print(json.dumps([before, {k.kernel.__name__: len(k.kernel.signatures) for k in kernels}]))
"""


def test_the_warm_up_compiles_the_position_loops_kernels_in_a_fresh_process():
    """The position step, the trajectory's step, its yaw turn, landing schedule and arrival test, and the set-point's
    feed-forward between position steps: none compiled (or loaded) at import, each once the warm-up has run."""
    before, after = script_output(SCRIPT, jit=True)
    assert set(after) == {"position_step", "trajectory_step", "yaw_turn", "descent_speed", "at_leg_end", "feed_forward"}
    assert not any(before.values()) and all(count == 1 for count in after.values()), (before, after)
