"""CPU cost of one 2 ms physics step per plant, and sim + FTC in one process (no sockets)."""
import time

from _common import emit, percentile_us

from autopilot.control import AttitudeSetpoint, load_profile, make_controller
from sim.disturbances import Disturbance
from sim.faults import Fault, FaultSet
from sim.inprocess import closed_loop
from sim.world import World, WorldConfig

STEPS = 5000


def main() -> None:
    for plant, airframe in (("ideal", "paper"), ("stand", "tri1"), ("free", "tri1")):
        af = load_profile(airframe).airframe
        world = World(af, WorldConfig(plant=plant, initial_eta_deg=(3, -2, 1)))
        world.state[2] = -10.0 if plant == "free" else world.state[2]
        samples = []
        clock = time.perf_counter_ns
        for _ in range(STEPS):
            t0 = clock()
            world.step((3.9, 3.9, 4.0), -0.1)
            samples.append(clock() - t0)
        emit(f"sim_step_us_median_{plant}", percentile_us(samples, 50), "us", substeps=world.config.substeps)
    for controller in ("ftc", "smc"):
        profile = load_profile("paper")
        world = World(profile.airframe, WorldConfig(plant="ideal", inertia_scale=(1.1, 1.1, 1.1)),
                      Disturbance(sines=[{"amplitude": [0.25, 0.2, 0.15], "freq_hz": 0.5}]),
                      FaultSet([Fault("servo_stuck", 1, 30.0, angle_deg=-2.5)]))
        hover = AttitudeSetpoint(thrust_n=profile.airframe.mass_kg * 9.80665)
        t0 = time.perf_counter()
        trace = closed_loop(world, make_controller(controller, profile), lambda t: hover, 20.0)
        wall = time.perf_counter() - t0
        emit(f"inprocess_speed_x_{controller}_ideal", trace.t_s[-1] / wall, "x real time", sim_s=float(trace.t_s[-1]))


if __name__ == "__main__":
    main()
