"""Shared helpers of the benchmark scripts: one JSON object per line on stdout."""
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))


def emit(metric: str, value: float, unit: str, **extra) -> None:
    print(json.dumps({"metric": metric, "value": round(float(value), 3), "unit": unit, **extra}), flush=True)


def percentile_us(samples_ns, q: float) -> float:
    ordered = sorted(samples_ns)
    return ordered[min(len(ordered) - 1, int(q / 100.0 * len(ordered)))] / 1000.0
