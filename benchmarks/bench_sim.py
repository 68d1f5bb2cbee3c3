"""CPU cost of one 2 ms physics step per plant, compiled and the same source interpreted; the start-up
cost of the compiled kernel (cold compile and warm cache); sim + controller in one process (no sockets), on
the ideal model and the stand (`closed_loop`: runs of steps in one compiled call, `sim/inprocess_kernels.py`),
and the whole flight stack in free flight.

The interpreted numbers come from this script run again with NUMBA_DISABLE_JIT=1 (sim/physics.py as plain
Python, fewer steps); the cold compile from a child whose NUMBA_CACHE_DIR is an empty temporary folder (the
real cache in sim/__pycache__ is left alone). See benchmarks/README.md.
"""
import math
import os
import subprocess
import sys
import tempfile
import time
from functools import partial
from pathlib import Path

from _common import INTERPRETED, emit, interpreted_medians, percentile_us

from autopilot.control import AttitudeSetpoint, load_profile, make_controller, warm_up
from gcs_tools.scenario import fly_inprocess
from sim import inprocess_kernels
from sim.disturbances import Disturbance
from sim.faults import Fault, FaultSet
from sim.inprocess import closed_loop, mahony_measure
from sim.scenario import load_scenario
from sim.world import World, WorldConfig

STEPS = 5000
INTERPRETED_STEPS = 300  # the same source without the JIT is ~100× slower
PLANTS = (("ideal", "paper"), ("stand", "tri1"), ("free", "tri1"))
INPROCESS = (("ftc", "paper", "ideal"), ("smc", "paper", "ideal"), ("ftc_wls", "tri1", "stand"),
             ("ftc_relaxed", "tri1", "stand"))
INPROCESS_SIM_S = 20.0
REPEATS = 3  # in-process runs per row: on a shared machine one run varies by 10-30 % (benchmarks/README.md)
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
    warm_up()  # the controllers' kernels load from the cache once per process, as FlightStack does: not timed
    inprocess_kernels.warm_up()  # and closed_loop's, on its first call
    rows = [(f"{controller}_{plant}", controller, airframe, plant, False) for controller, airframe, plant in INPROCESS]
    for tag, controller, airframe, plant, mahony in rows + [("ftc_relaxed_stand_mahony", "ftc_relaxed", "tri1",
                                                             "stand", True)]:
        extra = {"measure": "IMU + Mahony" if mahony else "truth", "sim_s": INPROCESS_SIM_S}
        fast = emit_best(f"inprocess_speed_x_{tag}", partial(inprocess_speed_x, controller, airframe, plant, mahony),
                         note="goal (issue 12): 200x for the physical FTCs", **extra)
        slow = emit_best(f"inprocess_speed_x_{tag}_python_steps",
                         partial(inprocess_speed_x, controller, airframe, plant, mahony, False),
                         note="the same, every step through the Python path (closed_loop(compiled=False))", **extra)
        emit(f"inprocess_compiled_runs_speedup_{tag}", fast / slow, "x")
    fast = emit_best("inprocess_speed_x_free_flight", free_flight_speed_x, scenario="hover_stuck",
                     note="goal (issue 12): 150x; the whole flight stack (Mahony, position estimator, commander, "
                          "position loop, ftc_relaxed) on the free plant, runs of steps compiled "
                          "(sim/flight_kernels.py)")
    slow = emit_best("inprocess_speed_x_free_flight_python_steps", partial(free_flight_speed_x, False),
                     scenario="hover_stuck", note="the same flight, every step through the Python path")
    emit("inprocess_compiled_runs_speedup_free_flight", fast / slow, "x")


def emit_best(metric: str, speed_x, **extra) -> float:
    """The fastest of REPEATS runs (as timeit takes the best: a run only gets slower from what else the machine
    does), every run beside it."""
    runs = [speed_x() for _ in range(REPEATS)]
    emit(metric, max(runs), "x real time", runs=[round(r, 1) for r in runs], **extra)
    return max(runs)


def inprocess_speed_x(controller: str, airframe: str, plant: str, mahony: bool = False, compiled: bool = True) -> float:
    """Sim + controller in one process, the tail servo stuck at 30 s: simulated s per wall s."""
    profile = load_profile(airframe)
    world = World(profile.airframe, WorldConfig(plant=plant, inertia_scale=(1.1, 1.1, 1.1)),
                  Disturbance(sines=[{"amplitude": [0.25, 0.2, 0.15], "freq_hz": 0.5}]),
                  FaultSet([Fault("servo_stuck", 1, 10.0, angle_deg=-2.5)]))
    hover = AttitudeSetpoint(thrust_n=profile.airframe.mass_kg * 9.80665)
    measure = mahony_measure() if mahony else None
    law = make_controller(controller, profile)  # built before the clock starts: the loop is what is timed
    t0 = time.perf_counter()
    trace = closed_loop(world, law, lambda t: hover, INPROCESS_SIM_S, diverge_deg=math.inf, measure=measure,
                        compiled=compiled)
    return float(trace.t_s[-1]) / (time.perf_counter() - t0)


def free_flight_speed_x(compiled: bool = True) -> float:
    """`hover_stuck` flown in-process by the whole flight stack: its own speed measurement (the loop only)."""
    _, speed = fly_inprocess(load_scenario("hover_stuck"), "ftc_relaxed", compiled)
    return speed

if __name__ == "__main__":
    main()
