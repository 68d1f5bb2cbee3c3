"""The campaign's proof on a sample: cases re-flown by the real SITL (tri-sim + tri-autopilot in lockstep,
MAVLink 2 over UDP, faults injected by the GCS) and reduced to the same row as in-process.

Each case's scenario is written to DIR/equivalence/case_N/scenario.toml (the sim reads its world, noise,
wind and scheduled faults from it) beside the run's MCAP log; rows go to equivalence.jsonl at once.
"""
from __future__ import annotations

import copy
import time
from pathlib import Path

from .plan import Case, Success
from .results import EQUIVALENCE_JOURNAL, EQUIVALENCE_TABLE, Journal, clean, inputs, judged, write_table


def _self_contained(case: Case) -> dict:
    """The case's table with the paths it names made absolute (it is written to another folder)."""
    data = copy.deepcopy(case.data)
    folder = Path(case.source).parent
    for key in ("mission_plan", "airframe"):
        value = data.get(key)
        if isinstance(value, str) and value.endswith((".plan", ".toml")) and not Path(value).is_absolute():
            data[key] = str((folder / value).resolve())
    return data


def fly_udp(case: Case, out_dir: Path, success: Success) -> dict:
    """One case over UDP between processes; the row's metrics come from its MCAP log."""
    import tomli_w

    from gcs_tools.report import load_run, scenario_plan
    from gcs_tools.scenario import _run_controllers
    from sim.scenario import load_scenario

    folder = out_dir / "equivalence" / f"case_{case.index:05d}"
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / "scenario.toml"
    path.write_text(tomli_w.dumps(_self_contained(case)))
    started = time.perf_counter()
    row = {"status": "ok", "error": None}
    try:
        sc = load_scenario(path)
        logs, speeds, items_reached = _run_controllers(sc, folder, [case.controller], log=lambda *_: None)
        plan = scenario_plan(sc)
        run = load_run(logs[case.controller], case.controller, plan, items_reached.get(case.controller))
        row.update(judged(run, sc, plan, success))
        row["sim_speed_x"] = round(speeds[0], 2)
    except Exception as exc:  # a failed SITL run is a row too: the report says so
        row.update(status="error", error=f"{type(exc).__name__}: {exc}", survived=False)
    row["wall_time_s"] = round(time.perf_counter() - started, 3)
    return row


def run_equivalence(cases: list[Case], out_dir: Path, success: Success, log=print) -> list[dict]:
    """Fly the sample's cases not yet in equivalence.jsonl, one at a time (each is three processes)."""
    journal = Journal(out_dir / EQUIVALENCE_JOURNAL)
    todo = [c for c in cases if c.index not in journal.rows]
    if todo:
        log(f"equivalence: re-flying {len(todo)} of {len(cases)} sampled cases over UDP")
    try:
        for case in todo:
            row = fly_udp(case, out_dir, success)
            journal.append(clean({**inputs(case), **row}))
            log(f"equivalence: case {case.index} ({case.controller}) {row['status']} in {row['wall_time_s']:.1f} s")
    finally:
        journal.close()
    rows = journal.sorted_rows()
    if rows:
        write_table(rows, out_dir / EQUIVALENCE_TABLE)
    return rows
