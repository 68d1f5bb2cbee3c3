"""CPU cost of one 2 ms physics step per plant, compiled and the same source interpreted; the start-up
cost of the compiled kernel (cold compile and warm cache); sim + FTC in one process (no sockets).

The interpreted numbers come from this script run again with NUMBA_DISABLE_JIT=1 (sim/physics.py as plain
Python, fewer steps); the cold compile from a child whose NUMBA_CACHE_DIR is an empty temporary folder (the
real cache in sim/__pycache__ is left alone). See benchmarks/README.md.
"""
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from _common import INTERPRETED, emit, interpreted_medians, percentile_us

from autopilot.control import AttitudeSetpoint, load_profile, make_controller
from sim.disturbances import Disturbance
from sim.faults import Fault, FaultSet
from sim.inprocess import closed_loop
from sim.world import World, WorldConfig

STEPS = 5000
INTERPRETED_STEPS = 300  # the same source without the JIT is ~100× slower
PLANTS = (("ideal", "paper"), ("stand", "tri1"), ("free", "tri1"))
ROOT = Path(__file__).resolve().parent.parent
START_SNIPPET = ("from autopilot.control import load_profile; from sim.world import World, WorldConfig; "
                 "World(load_profile('tri1').airframe, WorldConfig(plant='free')).step((1.0, 1.0, 1.0), 0.0)")


def step_medians_us(steps: int) -> dict[str, float]:
    """The median wall time of World.step per plant, µs, over `steps` steps from the same start."""
    medians = {}
    for plant, airframe in PLANTS:
        af = load_profile(airframe).airframe
        world = World(af, WorldConfig(plant=plant, initial_eta_deg=(3, -2, 1)))
        world.state[2] = -10.0 if plant == "free" else world.state[2]
        samples = []
        clock = time.perf_counter_ns
        for _ in range(steps):
            t0 = clock()
            world.step((3.9, 3.9, 4.0), -0.1)
            samples.append(clock() - t0)
        medians[plant] = percentile_us(samples, 50)
    return medians


def _child(env_extra: dict[str, str], *args: str) -> subprocess.CompletedProcess:
    env = {**os.environ, **env_extra}
    return subprocess.run([sys.executable, *args], cwd=ROOT, env=env, capture_output=True, text=True, check=True)


def start_s(env_extra: dict[str, str], code: str) -> float:
    """Wall time of a fresh interpreter running `code`."""
    t0 = time.perf_counter()
    _child(env_extra, "-c", code)
    return time.perf_counter() - t0


def main() -> None:
    steps = INTERPRETED_STEPS if INTERPRETED else STEPS
    compiled = step_medians_us(steps)
    for plant, _ in PLANTS:
        emit(f"sim_step_us_median_{plant}", compiled[plant], "us", substeps=4, steps=steps)
    if INTERPRETED:  # the child of interpreted_medians: the step times are all it is asked for
        return
    slow = interpreted_medians(__file__)
    for plant, _ in PLANTS:
        interpreted = slow[f"sim_step_us_median_{plant}"]
        emit(f"sim_step_us_median_{plant}_interpreted", interpreted, "us", substeps=4, steps=INTERPRETED_STEPS,
             env="NUMBA_DISABLE_JIT=1")
        emit(f"sim_step_speedup_{plant}", interpreted / compiled[plant], "x")
    with tempfile.TemporaryDirectory() as cache:
        emit("sim_compile_s_cold", start_s({"NUMBA_CACHE_DIR": cache}, "import sim.physics"), "s",
             note="a fresh interpreter importing sim/physics.py with an empty NUMBA_CACHE_DIR: compiles it")
    emit("sim_start_s_warm", start_s({}, START_SNIPPET), "s",
         note="a fresh interpreter: import, build a free-plant World, one step; kernels from sim/__pycache__")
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
