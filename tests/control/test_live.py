"""Controllers cache their kernel arguments (control/live.py): a parameter written in place must still reach
the very next step, exactly as if the controller had been built with it."""
import pytest

from autopilot.control import AttitudeSetpoint, load_profile, make_controller
from autopilot.control.allocation import WlsAllocator
from autopilot.control.live import LiveArgs
from autopilot.params import ParamRegistry, Settings

ETA, OMEGA = (0.01, -0.008, 0.02), (0.02, -0.03, 0.04)
SP = AttitudeSetpoint((0.0, 0.005, 0.01), thrust_n=10.0)

# one parameter per source each controller's arguments are built from (gains, airframe, weights, relaxed knobs)
WRITES = {
    "ftc": [("FTC_C1_R", 7.0), ("FTC_SIG2", 0.3), ("AF_JY", 0.031), ("AF_L3", 0.26), ("FTC_B0", 2.0)],
    "smc": [("SMC_K2_P", 9.0), ("AF_JZ", 0.05), ("AF_L1", 0.3)],
    "ftc_wls": [("FTC_BETA_P", 0.2), ("AF_JX", 0.02), ("AF_FMAX", 0.8)],
    "ftc_relaxed": [("FTC_C2_Y", 2.0), ("AF_JZ", 0.05), ("AF_FMAX", 0.8), ("FTC_RLX_LEAD", 0.0)],
}


def _forces(controller):
    """Two steps' outputs (an adaptation gain shows in the second)."""
    outs = [controller.step(ETA, OMEGA, SP, 0.002) for _ in range(2)]
    return [(out.forces_n, out.tilt_cmd_rad, out.torque_n_m, out.lambda_hat) for out in outs]


@pytest.mark.parametrize("name", WRITES)
def test_an_in_place_write_reaches_the_next_step(name):
    for param, value in WRITES[name]:
        profile = load_profile("paper" if name in ("ftc", "smc") else "tri1")
        registry = ParamRegistry(profile, Settings(hover_thrust_n=12.0))
        running = make_controller(name, profile)
        before = _forces(running)
        registry.set(param, value)
        running.reset()  # the state starts over (λ̂0 reads the geometry); the cached arguments do not
        after = _forces(running)
        fresh = make_controller(name, profile)
        assert after == _forces(fresh), param  # bit for bit what a controller built with the new value does
        assert after != before, param  # and the write did change the law's output


def test_a_weight_written_in_place_reaches_the_allocator():
    profile = load_profile("tri1")
    allocator = WlsAllocator(profile.airframe, profile.allocation.weights)
    demand = ((0.5, -0.8, 0.6), 25.0)  # beyond the motors: the weights decide what gives
    before = allocator.allocate(*demand)
    profile.allocation.weights[3] = 1e5  # thrust above roll and pitch
    after = allocator.allocate(*demand)
    assert after == WlsAllocator(profile.airframe, profile.allocation.weights).allocate(*demand) and after != before


def test_a_failing_build_is_not_cached():
    class Box:
        def __init__(self):
            self.x = 1.0

    box = Box()
    calls = []

    def build():
        calls.append(box.x)
        if box.x < 0:
            raise ValueError("negative")
        return box.x * 2

    args = LiveArgs(build, box)
    assert args.get() == 2.0 and args.get() == 2.0 and calls == [1.0]  # built once while nothing changes
    box.x = -1.0
    for _ in range(2):  # a refused value raises every time, never serves the old arguments
        with pytest.raises(ValueError):
            args.get()
    box.x = 3.0
    assert args.get() == 6.0


def test_a_list_source_is_compared_by_value():
    weights = [1.0, 2.0]
    args = LiveArgs(lambda: sum(weights), weights)
    assert args.get() == 3.0
    weights[1] = 5.0
    assert args.get() == 6.0
