"""CPU time of one position-cascade step and one trajectory step over 10⁴ steps of a 20 m leg."""
import math
import time

from _common import emit, percentile_us

from autopilot.control import load_profile
from autopilot.control.position import PositionController
from autopilot.control.trajectory import Trajectory

STEPS = 10_000
DT = 0.002


def main() -> None:
    af = load_profile("tri1").airframe
    traj = Trajectory(position_ned=(0.0, 0.0, -10.0), yaw_rad=0.0)
    traj.start_leg((20.0, 0.0, -10.0), 3.0)
    ctl = PositionController(af)
    clock = time.perf_counter_ns
    traj_ns, pos_ns, both_ns = [], [], []
    for k in range(STEPS):
        if traj.arrived:
            traj.start_leg((0.0, 0.0, -10.0) if traj.position_ned()[0] > 10.0 else (20.0, 0.0, -10.0))
        position = (traj.position_ned()[0] + 0.1 * math.sin(0.01 * k), 0.05 * math.cos(0.013 * k), -10.0)
        t0 = clock()
        sp = traj.step(DT)
        t1 = clock()
        ctl.step(position, sp.velocity_ned, sp, DT)
        t2 = clock()
        traj_ns.append(t1 - t0)
        pos_ns.append(t2 - t1)
        both_ns.append(t2 - t0)
    emit("position_step_us_median", percentile_us(pos_ns, 50), "us", steps=STEPS)
    emit("trajectory_step_us_median", percentile_us(traj_ns, 50), "us", steps=STEPS)
    emit("position_and_trajectory_step_us_median", percentile_us(both_ns, 50), "us", steps=STEPS)
    emit("position_and_trajectory_step_us_p99", percentile_us(both_ns, 99), "us", steps=STEPS)


if __name__ == "__main__":
    main()
