"""Run every benchmark; each prints JSON lines, and the last line here summarises them all. A script that fails is
named in the summary (`failed`, its error on stderr) and makes the exit status 1."""
import json
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
SCRIPTS = ["bench_controller.py", "bench_position.py", "bench_estimator.py", "bench_sim.py", "bench_link.py",
           "bench_sitl.py", "trace_lockstep.py", "bench_realtime.py", "bench_campaign.py"]


def main(scripts: list[str] | None = None) -> int:
    """`scripts`: paths or names in this folder (default: all of SCRIPTS)."""
    summary, failed = {}, []
    for script in scripts or SCRIPTS:
        done = subprocess.run([sys.executable, str(HERE / script)], capture_output=True, text=True)
        for line in done.stdout.splitlines():
            print(line, flush=True)
            try:
                row = json.loads(line)
                summary[row["metric"]] = row["value"]
            except (ValueError, KeyError):
                pass
        if done.returncode != 0:
            failed.append(script)
            print(f"{script} failed (exit {done.returncode}):\n{done.stderr}", file=sys.stderr)
    print(json.dumps({"metric": "summary", "value": len(summary), "metrics": summary, "failed": failed}))
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
