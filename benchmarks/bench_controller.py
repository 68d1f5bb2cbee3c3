"""CPU time of one controller step (FTC, SMC, physical FTC) over 10⁴ steps of a real trajectory, compiled
(the Numba kernels) and the same source interpreted (NUMBA_DISABLE_JIT=1, a child process of this run)."""
import math
import time

from _common import INTERPRETED, emit, interpreted_medians, percentile_us

from autopilot.control import AttitudeSetpoint, load_profile, make_controller

STEPS = 10_000


def main() -> None:
    profile = load_profile("paper")
    states = [((0.1 * math.sin(0.01 * k), 0.05 * math.cos(0.013 * k), 0.02 * math.sin(0.007 * k)),
               (0.3 * math.cos(0.01 * k), -0.2 * math.sin(0.013 * k), 0.1 * math.cos(0.007 * k)))
              for k in range(STEPS)]
    sp = AttitudeSetpoint(thrust_n=profile.airframe.mass_kg * 9.80665)
    medians = {}
    for name in ("ftc", "smc", "ftc_wls"):
        ctl = make_controller(name, profile)
        samples = []
        clock = time.perf_counter_ns
        for eta, omega in states:
            t0 = clock()
            ctl.step(eta, omega, sp, 0.002)
            samples.append(clock() - t0)
        medians[name] = percentile_us(samples, 50)
        emit(f"{name}_step_us_median", medians[name], "us", steps=STEPS)
        emit(f"{name}_step_us_p99", percentile_us(samples, 99), "us", steps=STEPS)
    if INTERPRETED:
        return
    slow = interpreted_medians(__file__)
    for name, median in medians.items():
        emit(f"{name}_step_us_median_interpreted", slow[f"{name}_step_us_median"], "us", steps=STEPS)
        emit(f"{name}_compiled_speedup", slow[f"{name}_step_us_median"] / median, "x")


if __name__ == "__main__":
    main()
