"""CPU time of the autopilot's estimators per call, compiled and interpreted, and their start-up time.

Per call, on a tumbling, accelerating vehicle with sensor noise (inputs precomputed, the clock around the call):
the attitude filter's `MahonyEstimator.update` (500 Hz), the position estimator's `predict` (500 Hz),
`update_gps` (10 Hz) and `update_baro` (50 Hz), `kinematic_acceleration_ned`, and the flight stack's whole
estimate step as `FlightStack._estimate` makes it (attitude update, R(q)·f + g, predict, the baro and GPS
updates when due, the position/velocity read-outs).

The same source is timed twice in one run: compiled here, and interpreted in a child process with
NUMBA_DISABLE_JIT=1 (`*_interpreted_us_median`, and `*_speedup` = interpreted / compiled); ROUNDS times,
interleaved, each metric from its best round (the machine may be busy with other work). Start-up: a child
imports the estimators and makes one call of each with an empty Numba cache (`NUMBA_CACHE_DIR` set to a fresh
directory: the first run after an install, which compiles), then another child with that cache filled.
`--against REV` also times the estimators of a git revision with this harness, in the same run.
"""
import argparse
import json
import math
import os
import shutil
import subprocess
import sys
import tempfile
import time

from _common import emit, percentile_us

STEPS = 20_000
DT_S = 0.002
GPS_EVERY, BARO_EVERY = 50, 10
CALLS = ("mahony_update", "predict", "gps_update", "baro_update", "kinematic_acceleration", "estimate_step")
ROUNDS = 3  # each measurement this many times, interleaved; the best round counts


def _inputs(steps: int):
    """gyro, accel, mag (body, with noise) of a vehicle turning about all axes while it accelerates; and the
    GPS position/velocity and baro altitude of a circle, as tuples of Python floats."""
    import numpy as np

    from autopilot.control.model import GRAVITY_M_S2, matTvec, quat_to_rotation

    rng = np.random.default_rng(7)
    noise = rng.normal(0.0, 1.0, (steps, 9)).tolist()
    q = (1.0, 0.0, 0.0, 0.0)
    rows = []
    for k in range(steps):
        t = k * DT_S
        w = (0.4 * math.sin(0.7 * t), 0.3 * math.cos(0.5 * t), 0.5 * math.sin(0.3 * t))
        rot = quat_to_rotation(q)
        a_ned = (0.5 * math.sin(0.5 * t), 0.5 * math.cos(0.5 * t), 0.1 * math.sin(t))
        f_body = matTvec(rot, (a_ned[0], a_ned[1], a_ned[2] - GRAVITY_M_S2))
        m_body = matTvec(rot, (0.21, 0.0, 0.43))
        z = noise[k]
        rows.append((tuple(w[i] + 0.01 * z[i] for i in range(3)), tuple(f_body[i] + 0.3 * z[3 + i] for i in range(3)),
                     tuple(m_body[i] + 0.01 * z[6 + i] for i in range(3)), a_ned))
        qw, qx, qy, qz = q
        h = 0.5 * DT_S
        q = (qw + h * (-qx * w[0] - qy * w[1] - qz * w[2]), qx + h * (qw * w[0] + qy * w[2] - qz * w[1]),
             qy + h * (qw * w[1] - qx * w[2] + qz * w[0]), qz + h * (qw * w[2] + qx * w[1] - qy * w[0]))
        n = math.sqrt(sum(c * c for c in q))
        q = tuple(c / n for c in q)
    gps = {}
    for k in range(0, steps, GPS_EVERY):
        m = k * DT_S - 0.1
        gps[k] = ((-2.0 * math.sin(0.5 * m), 2.0 * math.cos(0.5 * m) - 2.0, 0.1 * math.sin(m)),
                  (-math.cos(0.5 * m), -math.sin(0.5 * m), 0.1 * math.cos(m)))
    baro = {k: 0.1 * math.cos(k * DT_S) for k in range(0, steps, BARO_EVERY)}
    return rows, gps, baro


def measure(steps: int = STEPS) -> dict:
    """Median, p99 and mean µs per call of each of CALLS (and of the estimate-step variants this tree has),
    after an untimed warm-up pass."""
    from autopilot.control.model import quat_to_rotation
    from autopilot.estimator import MahonyEstimator
    from autopilot.position_estimator import PositionEstimator, kinematic_acceleration_ned

    rows, gps, baro = _inputs(steps)
    clock = time.perf_counter_ns
    ns = {name: [] for name in CALLS}
    for timed in (False, True):
        n = steps if timed else 200
        att, pe = MahonyEstimator(), PositionEstimator()  # the parts, one at a time
        for k in range(n):
            gyro, accel, mag, a_ned = rows[k]
            t0 = clock()
            att.update(gyro, accel, mag, DT_S, a_ned, 0.2)
            t1 = clock()
            pe.predict(a_ned, DT_S)
            t2 = clock()
            rot = quat_to_rotation(att.q)
            t3 = clock()
            kinematic_acceleration_ned(rot, accel)
            t4 = clock()
            if k in baro:
                t5 = clock()
                pe.update_baro(k * DT_S, baro[k])
                ns["baro_update"].append(clock() - t5)
            if k in gps:
                t5 = clock()
                pe.update_gps(k * DT_S, gps[k][0], gps[k][1], 0.5, 0.8, 3)
                ns["gps_update"].append(clock() - t5)
            ns["mahony_update"].append(t1 - t0)
            ns["predict"].append(t2 - t1)
            ns["kinematic_acceleration"].append(t4 - t3)
        att, pe = MahonyEstimator(), PositionEstimator()
        for k in range(n):  # FlightStack._estimate with the Mahony filter, as it is written there
            gyro, accel, mag, a_ned = rows[k]
            t0 = clock()
            eta, omega = att.update(gyro, accel, mag, DT_S, a_ned, 0.2)
            if att.q is not None and hasattr(pe, "predict_attitude"):
                pe.predict_attitude(att.q, accel, DT_S)
            elif att.q is not None:  # a revision (--against) from before predict_attitude
                pe.predict(kinematic_acceleration_ned(quat_to_rotation(att.q), accel), DT_S)
            if k in baro:
                pe.update_baro(k * DT_S, baro[k])
            if k in gps:
                pe.update_gps(k * DT_S, gps[k][0], gps[k][1], 0.5, 0.8, 3)
            pe.position_ned, pe.velocity_ned  # the read-outs the stack takes
            ns["estimate_step"].append(clock() - t0)
        if not timed:
            ns = {name: [] for name in ns}
    return {name: {"median": percentile_us(v, 50), "p99": percentile_us(v, 99),
                   "mean": sum(v) / len(v) / 1000.0, "calls": len(v)} for name, v in ns.items() if v}


def startup() -> dict:
    """Seconds to import numpy, numba, then the estimators, and to make the first call of each."""
    t0 = time.perf_counter()
    import numpy  # noqa: F401
    t1 = time.perf_counter()
    import numba  # noqa: F401
    t2 = time.perf_counter()
    from autopilot.estimator import MahonyEstimator
    from autopilot.position_estimator import PositionEstimator, kinematic_acceleration_ned
    t3 = time.perf_counter()
    att, pe = MahonyEstimator(), PositionEstimator()
    att.update((0.0, 0.0, 0.0), (0.0, 0.0, -9.8), (0.21, 0.0, 0.43), DT_S)
    pe.predict(kinematic_acceleration_ned(((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)), (0.0, 0.0, -9.8)), DT_S)
    pe.update_baro(0.0, 0.0)
    pe.update_gps(0.0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.5, 0.8, 3)
    pe.reset((0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    pe.move_origin((0.0, 0.0, 0.0))
    t4 = time.perf_counter()
    return {"numpy_import_s": t1 - t0, "numba_import_s": t2 - t1, "import_s": t3 - t2, "first_calls_s": t4 - t3}


def _child(mode: str, script: str = __file__, **env) -> dict:
    done = subprocess.run([sys.executable, os.path.abspath(script), mode], capture_output=True, text=True,
                          env={**os.environ, **env}, check=True)
    return json.loads(done.stdout.splitlines()[-1])


def _measure_at(ref: str) -> dict:
    """`measure` on the estimators of git revision `ref` (its autopilot/ extracted to a temporary directory),
    with this harness."""
    here = os.path.dirname(os.path.abspath(__file__))
    with tempfile.TemporaryDirectory() as tree:
        archive = subprocess.run(["git", "-C", os.path.dirname(here), "archive", ref, "autopilot"],
                                 capture_output=True, check=True)
        subprocess.run(["tar", "-x", "-C", tree], input=archive.stdout, check=True)
        os.mkdir(os.path.join(tree, "benchmarks"))
        for name in ("_common.py", os.path.basename(__file__)):
            shutil.copy(os.path.join(here, name), os.path.join(tree, "benchmarks", name))
        return _child("--measure", os.path.join(tree, "benchmarks", os.path.basename(__file__)))


def _best(results: list[dict]) -> dict:
    """Per call, the round with the lowest median (the least disturbed by whatever else the machine ran)."""
    calls = {call for r in results for call in r}
    return {call: min((r[call] for r in results if call in r), key=lambda m: m["median"]) for call in calls}


def _name(call: str) -> str:
    return f"position_estimator_{call}" if call in ("predict", "gps_update", "baro_update") else f"estimator_{call}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--against", metavar="REV", help="also time the estimators of this git revision "
                        "(e.g. the commit before a change): *_REV_us_median and *_vs_REV ratios")
    parser.add_argument("--measure", action="store_true", help=argparse.SUPPRESS)  # child modes
    parser.add_argument("--startup", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.measure:
        print(json.dumps(measure()))
        return
    if args.startup:
        print(json.dumps(startup()))
        return
    rounds = {"compiled": [], "interpreted": [], "before": []}
    for _ in range(ROUNDS):  # interleaved, so that a load on the machine hits all of them alike
        rounds["compiled"].append(measure())
        rounds["interpreted"].append(_child("--measure", NUMBA_DISABLE_JIT="1"))
        if args.against:
            rounds["before"].append(_measure_at(args.against))
    compiled, interpreted, before = (_best(rounds[k]) for k in ("compiled", "interpreted", "before"))
    tag = (args.against or "").replace("~", "_").replace("^", "_")
    for call in CALLS:
        if call not in compiled:
            continue
        c, i = compiled[call], interpreted[call]
        emit(f"{_name(call)}_us_median", c["median"], "us", calls=c["calls"], mean_us=round(c["mean"], 3))
        emit(f"{_name(call)}_us_p99", c["p99"], "us", calls=c["calls"])
        emit(f"{_name(call)}_interpreted_us_median", i["median"], "us", calls=i["calls"], mean_us=round(i["mean"], 3),
             note="the same source with NUMBA_DISABLE_JIT=1")
        emit(f"{_name(call)}_speedup", i["median"] / c["median"], "ratio", note="interpreted / compiled median")
        if call in before:
            b = before[call]
            emit(f"{_name(call)}_{tag}_us_median", b["median"], "us", calls=b["calls"], mean_us=round(b["mean"], 3),
                 note=f"git revision {args.against}, same harness")
            emit(f"{_name(call)}_vs_{tag}", b["median"] / c["median"], "ratio", note=f"{args.against} / now, median")
    with tempfile.TemporaryDirectory() as cache:
        cold = _child("--startup", NUMBA_CACHE_DIR=cache)
        warm = _child("--startup", NUMBA_CACHE_DIR=cache)
    note = "import of autopilot.estimator + position_estimator (and what they import) and the first call of each"
    emit("estimator_cold_start_s", cold["import_s"] + cold["first_calls_s"], "s",
         **{k: round(v, 3) for k, v in cold.items()}, note="empty Numba cache (compiles): " + note)
    emit("estimator_warm_start_s", warm["import_s"] + warm["first_calls_s"], "s",
         **{k: round(v, 3) for k, v in warm.items()}, note="cache filled: " + note + "; numpy/numba imports apart")


if __name__ == "__main__":
    main()
