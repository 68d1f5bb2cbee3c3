"""CPU time of the position estimator's 500 Hz predict, a GPS update and a baro update, on a moving vehicle."""
import math
import time

from _common import emit, percentile_us

from autopilot.position_estimator import PositionEstimator

STEPS = 20_000
DT_S = 0.002


def main() -> None:
    est = PositionEstimator()
    clock = time.perf_counter_ns
    predict_ns, gps_ns, baro_ns = [], [], []
    for k in range(STEPS):
        t = k * DT_S
        accel = (0.5 * math.sin(0.5 * t), 0.5 * math.cos(0.5 * t), 0.1 * math.sin(t))
        t0 = clock()
        est.predict(accel, DT_S)
        predict_ns.append(clock() - t0)
        if k % 10 == 0:
            t0 = clock()
            est.update_baro(t, 0.1 * math.cos(t))
            baro_ns.append(clock() - t0)
        if k % 50 == 0:
            m = t - 0.1
            pos = (-2.0 * math.sin(0.5 * m), 2.0 * math.cos(0.5 * m) - 2.0, 0.1 * math.sin(m))
            vel = (-math.cos(0.5 * m), -math.sin(0.5 * m), 0.1 * math.cos(m))
            t0 = clock()
            est.update_gps(t, pos, vel, 0.5, 0.8, 3)
            gps_ns.append(clock() - t0)
    for name, samples in (("predict", predict_ns), ("gps_update", gps_ns), ("baro_update", baro_ns)):
        emit(f"position_estimator_{name}_us_median", percentile_us(samples, 50), "us", calls=len(samples))
        emit(f"position_estimator_{name}_us_p99", percentile_us(samples, 99), "us", calls=len(samples))


if __name__ == "__main__":
    main()
