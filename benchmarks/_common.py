"""Shared helpers of the benchmark scripts: one JSON object per line on stdout."""
import json
import os
import subprocess
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))


def emit(metric: str, value: float, unit: str, **extra) -> None:
    print(json.dumps({"metric": metric, "value": round(float(value), 3), "unit": unit, **extra}), flush=True)


def percentile_us(samples_ns, q: float) -> float:
    ordered = sorted(samples_ns)
    return ordered[min(len(ordered) - 1, int(q / 100.0 * len(ordered)))] / 1000.0


INTERPRETED = os.environ.get("NUMBA_DISABLE_JIT") == "1"


def interpreted_medians(script: str) -> dict[str, float]:
    """The same script run with NUMBA_DISABLE_JIT=1: the compiled kernels' own source, interpreted.
    Returns its metrics by name (the caller prints the ratios), so both numbers come from one run."""
    env = {**os.environ, "NUMBA_DISABLE_JIT": "1"}
    done = subprocess.run([sys.executable, script], capture_output=True, text=True, env=env, check=True)
    rows = [json.loads(line) for line in done.stdout.splitlines() if line.startswith("{")]
    return {row["metric"]: row["value"] for row in rows}
