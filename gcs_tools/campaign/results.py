"""One case flown and reduced to one row of the campaign's table; the table kept on disk.

A row is the case's inputs (`inputs`) and what happened (`outcome_columns` of the report's own metrics:
`gcs_tools.report.run_results`), so a campaign judges a run exactly as `tri-gcs scenario run` does.
The journal (cases.jsonl) gets each finished row at once, flushed and synced: a campaign killed at any
moment loses at most the line being written, which a resume drops and flies again. results.parquet is
written from it, sorted by case index.
"""
from __future__ import annotations

import json
import math
import os
import signal
import time
from contextlib import contextmanager
from pathlib import Path

from .plan import Case, Success

META = "campaign.json"  # the campaign's name, digest, axes, heat-map axes, success criteria, description
JOURNAL = "cases.jsonl"
TABLE = "results.parquet"
EQUIVALENCE_JOURNAL = "equivalence.jsonl"
EQUIVALENCE_TABLE = "equivalence.parquet"
AXIS_NAMES = ("roll", "pitch", "yaw")
# columns that say how fast a case ran, not what it did: a resumed or re-run campaign differs only here
TIMING_COLUMNS = ("wall_time_s", "sim_speed_x")


class CaseTimeout(BaseException):
    """Not an Exception: no `except Exception` on the way may swallow it."""


TIMEOUT_REPEAT_S = 0.5  # the alarm fires again this often until the case has stopped


@contextmanager
def time_limit(seconds: float):
    """SIGALRM after `seconds` of wall time raises CaseTimeout in this (the worker's main) thread, and
    again every TIMEOUT_REPEAT_S: a handler that runs where Python ignores exceptions (a __del__ during
    garbage collection) cannot let the case run on."""
    def expire(*_):
        raise CaseTimeout(f"timed out after {seconds:g} s of wall time")

    previous = signal.signal(signal.SIGALRM, expire)
    signal.setitimer(signal.ITIMER_REAL, seconds, TIMEOUT_REPEAT_S)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0.0)
        signal.signal(signal.SIGALRM, previous)


def inputs(case: Case) -> dict:
    """What the case is: its index, group, controller and plant, the effective fault, wind and mismatch
    (whether an axis set them or the base scenario did), and every axis value as listed or drawn."""
    data = case.data
    fault = next(iter([f for f in data.get("faults", []) if f.get("kind") != "clear"] + data.get("sim_faults", [])),
                 None)
    mean = data.get("wind", {}).get("mean_ned_m_s", [0.0, 0.0, 0.0])
    world = data.get("world", {})
    row = {"index": case.index, "group": case.group, "scenario": Path(case.source).stem, "controller": case.controller,
           "plant": data.get("plant", "ideal"), "duration_s": float(data.get("duration_s", 60.0)),
           "fault_kind": fault["kind"] if fault else "none",
           "fault_time_s": None if fault is None else float(fault.get("t_s", fault.get("start_s"))),
           "stuck_angle_deg": None if fault is None or fault.get("angle_deg") is None else float(fault["angle_deg"]),
           "wind_m_s": round(math.hypot(mean[0], mean[1]), 6),
           "mass_scale": float(world.get("mass_scale", 1.0)),
           "inertia_scale": float(world.get("inertia_scale", [1.0])[0]), "seed": int(data.get("seed", 0))}
    # what the case is wins over what an axis asked (a stuck angle means nothing for a motor fault)
    return {**{k: v for k, v in case.values.items() if k != "scenario"}, **row}


def outcome_columns(result: dict, success: Success) -> dict:
    """A run's metrics (one entry of report_runs' "runs") as flat columns, with the survival verdict."""
    pre, post = result["pre_fault"], result["post_fault"]
    row = {"diverged": bool(result["diverged"]), "diverged_at_s": result["diverged_at_s"],
           "yaw_relaxed": bool(result["yaw_relaxed"])}
    for window, stats in (("pre", pre), ("post", post)):
        for i, axis in enumerate(AXIS_NAMES):
            row[f"{window}_max_{axis}_deg"] = stats["max_abs_deg"][i]
            row[f"{window}_rms_{axis}_deg"] = stats["rms_deg"][i]
    lost = [t for t in result["lost_at_s"] if t is not None]
    row["lost_at_s"] = min(lost) if lost else None
    row["thrust_direction_post_max_deg"] = result["thrust_direction_error_deg"]["post_fault"]["max"]
    spin = result.get("spin_rate_rad_s", {"mean": None, "max": None})
    row["spin_mean_rad_s"], row["spin_max_rad_s"] = spin["mean"], spin["max"]
    flight = result.get("flight")
    row["flight"] = flight is not None
    for key in ("completed", "horizontal_error_max_after_fault_m", "altitude_error_max_after_fault_m",
                "cross_track_max_m", "hold_error_max_m", "landing_error_m", "touchdown_speed_m_s", "max_tilt_deg"):
        row[key] = None if flight is None else flight[key]
    row["survived"] = survived(row, success)
    row["outcome"] = result["outcome"]
    return row


def survived(row: dict, success: Success) -> bool:
    """Attitude experiments: held (no judged axis beyond success.attitude_deg after settling, never
    diverged). Flights: landed and disarmed after the last item, touchdown, landing point and the
    after-fault (or, healthy, cross-track) horizontal error within their limits."""
    if row["diverged"]:
        return False
    if not row["flight"]:
        return row["lost_at_s"] is None
    horizontal = row["horizontal_error_max_after_fault_m"]
    if horizontal is None:
        horizontal = row["cross_track_max_m"]
    return bool(row["completed"] and row["touchdown_speed_m_s"] is not None
                and row["touchdown_speed_m_s"] <= success.touchdown_m_s
                and row["landing_error_m"] is not None and row["landing_error_m"] <= success.landing_m
                and (horizontal is None or horizontal <= success.horizontal_m))


def judged(run, sc, plan, success: Success) -> dict:
    """A flown run's columns: the report's own metrics for the scenario, then the verdict."""
    from gcs_tools.report import run_results

    _, results = run_results([run], sc.fault_time_s, sc.pre_fault_from_s, plan, success.attitude_deg)
    return outcome_columns(results[run.name], success)


def run_case(case: Case, timeout_s: float, success: Success) -> dict:
    """Fly one case in-process and return its row. Never raises for the case's own failure: an error or
    a time-out is the row's status, with its message, so the campaign goes on."""
    from gcs_tools.report import scenario_plan
    from gcs_tools.scenario import fly_inprocess

    started = time.perf_counter()
    row = {"status": "ok", "error": None}
    try:
        with time_limit(timeout_s):
            sc = case.scenario()
            run, speed = fly_inprocess(sc, case.controller)
            row.update(judged(run, sc, scenario_plan(sc), success))
        row["sim_time_s"] = round(float(run.t_s[-1]), 3) if len(run.t_s) else 0.0
        row["sim_speed_x"] = round(speed, 2)
    except CaseTimeout as exc:
        row.update(status="timeout", error=str(exc), survived=False)
    except Exception as exc:  # a case's own crash is data, not the campaign's end
        row.update(status="error", error=f"{type(exc).__name__}: {exc}", survived=False)
    row["wall_time_s"] = round(time.perf_counter() - started, 3)
    return row


def failed_row(status: str, error: str) -> dict:
    """The row of a case whose worker died under it (no result came back)."""
    return {"status": status, "error": error, "survived": False}


class Journal:
    """An append-only JSON-lines file of finished rows, keyed by case index."""

    def __init__(self, path: Path, repair: bool = True):
        """`repair`: cut a torn last line off the file (only its writer may; a reader leaves it)."""
        self.path = Path(path)
        self.rows: dict[int, dict] = {}
        if self.path.is_file():
            text = self.path.read_text()
            keep = text[:text.rfind("\n") + 1]  # a line torn by a kill has no newline yet: fly it again
            for line in keep.splitlines():
                try:
                    row = json.loads(line)
                except json.JSONDecodeError:
                    continue
                self.rows[int(row["index"])] = row
            if repair and keep != text:
                self.path.write_text(keep)
        self._file = None

    def append(self, row: dict) -> None:
        if self._file is None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._file = open(self.path, "a")
        self._file.write(json.dumps(row, allow_nan=False, default=_plain) + "\n")
        self._file.flush()
        os.fsync(self._file.fileno())
        self.rows[int(row["index"])] = row

    def close(self) -> None:
        if self._file is not None:
            self._file.close()
            self._file = None

    def sorted_rows(self) -> list[dict]:
        return [self.rows[i] for i in sorted(self.rows)]


def _plain(value):
    if hasattr(value, "item"):  # a numpy scalar
        return value.item()
    raise TypeError(f"not JSON: {value!r}")


def clean(row: dict) -> dict:
    """JSON has no NaN or infinity: they travel as null."""
    return {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in row.items()}


def write_table(rows: list[dict], path: Path) -> None:
    """Parquet, one row per case, every column in every row (None where a case has no value)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    columns: list[str] = []
    for row in rows:
        columns += [k for k in row if k not in columns]
    table = pa.Table.from_pylist([{c: row.get(c) for c in columns} for row in rows])
    import tempfile

    fd, tmp = tempfile.mkstemp(dir=Path(path).parent, prefix=".results-", suffix=".tmp")
    os.close(fd)
    try:
        pq.write_table(table, tmp)
        os.replace(tmp, path)  # a reader never sees half a table
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def read_table(path: Path) -> list[dict]:
    import pyarrow.parquet as pq

    return pq.read_table(path).to_pylist()
