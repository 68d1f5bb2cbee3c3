"""Campaign throughput: 60 s-sim-time cases per minute per core, and the speed-up from 1 to 2 workers.

The same cases (tail servo stuck at six angles: the paper's FTC and the SMC on the ideal model,
ftc_relaxed on the stand and in a free-flight hover with the Mahony + GPS estimator), flown by the
local backend once with one worker and once with two, in this run. The projection for 1000 cases
uses the two-worker rate of this mix.
"""
import os
import sys
import tempfile
import time
from pathlib import Path

from _common import emit

from gcs_tools.campaign.plan import load_campaign
from gcs_tools.campaign.results import read_table
from gcs_tools.campaign.runner import run_campaign

CAMPAIGN = """
name = "bench_campaign"
seed = 11
equivalence = 0.0

[[groups]]
name = "ideal"
scenario = "paper_table1"
controllers = ["ftc", "smc"]
[groups.grid]
duration_s = [60.0]
stuck_angle_deg = [-10.0, -2.5, 5.0]

[[groups]]
name = "stand"
scenario = "paper_table1_stand"
controllers = ["ftc_relaxed"]
[groups.grid]
duration_s = [60.0]
stuck_angle_deg = [-10.0, -2.5, 5.0]

[[groups]]
name = "free"
scenario = "hover_stuck"
controllers = ["ftc_relaxed"]
[groups.grid]
duration_s = [60.0]
stuck_angle_deg = [-10.0, -2.5, 0.0]
"""


def fly(campaign, workers: int) -> tuple[float, list[dict]]:
    with tempfile.TemporaryDirectory() as out:
        started = time.perf_counter()
        run_campaign(campaign, out, workers=workers, log=lambda *_: None, progress=False, report=False)
        wall = time.perf_counter() - started
        return wall, read_table(Path(out) / "results.parquet")


def main() -> int:
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "bench_campaign.toml"
        path.write_text(CAMPAIGN)
        campaign = load_campaign(path)
    n = len(campaign.cases)
    fly(campaign, 2)  # warm: kernels loaded, files cached
    one_wall, rows = fly(campaign, 1)
    two_wall, _ = fly(campaign, 2)
    bad = [r for r in rows if r["status"] != "ok" or r["sim_time_s"] < 59.9]
    if bad:
        print(f"bench_campaign: {len(bad)} cases did not fly 60 s: {bad[0]}", file=sys.stderr)
        return 1
    per_core = n / one_wall * 60.0
    emit("campaign_cases_per_min_per_core", per_core, "cases/min", cases=n, sim_s_per_case=60.0,
         wall_s_1_worker=round(one_wall, 2))
    for plant in ("ideal", "stand", "free"):
        mine = [r for r in rows if r["plant"] == plant]
        emit(f"campaign_case_wall_s_{plant}", sum(r["wall_time_s"] for r in mine) / len(mine), "s",
             controllers=sorted({r["controller"] for r in mine}))
    emit("campaign_speedup_2_workers", one_wall / two_wall, "x", wall_s_2_workers=round(two_wall, 2),
         cores=os.cpu_count())
    emit("campaign_1000_cases_min_projected", 1000 / (n / two_wall) / 60.0, "min", goal_min=10.0, workers=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
