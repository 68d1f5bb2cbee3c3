"""The benchmark tools run and say what they measure: `trace_lockstep.py`'s segments from known stamps, and the
tool end to end against real daemons (it broke once, silently, when the pairs began to be forked: `run_all.py`
printed its error and went on)."""
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

BENCHMARKS = Path(__file__).resolve().parents[1] / "benchmarks"
sys.path.insert(0, str(BENCHMARKS))

import trace_lockstep as tl  # noqa: E402

SEGMENTS_US = {"sim_sendto": 9.0, "sim_to_autopilot": 20.0, "autopilot_answer": 12.0, "autopilot_sendto": 8.0,
               "answer_to_sim": 15.0, "sim_step": 11.0, "autopilot_after_answer": 30.0}


def _stamps(steps: int, jitter_us=lambda k: 0.0):
    """The two daemons' stamps (ns, kind) for `steps` steps of SEGMENTS_US, step k's answer `jitter_us(k)` longer."""
    sim, ap, t = [], [], 1_000_000.0
    for k in range(steps):
        seg = dict(SEGMENTS_US, autopilot_answer=SEGMENTS_US["autopilot_answer"] + jitter_us(k))
        sim.append((t, tl.SIM_SENT))
        sim.append((t + seg["sim_sendto"], tl.SIM_SEND_RETURNED))
        received = t + seg["sim_to_autopilot"]
        ap.append((received, tl.AP_RECEIVED))
        sent = received + seg["autopilot_answer"]
        ap.append((sent, tl.AP_SENT))
        ap.append((sent + seg["autopilot_sendto"], tl.AP_SEND_RETURNED))
        ap.append((sent + seg["autopilot_after_answer"], tl.AP_DONE))
        back = sent + seg["answer_to_sim"]
        sim.append((back, tl.SIM_RECEIVED))
        t = back + seg["sim_step"]
    return tuple(np.array([(round(us * 1000), kind) for us, kind in rows], dtype=np.int64) for rows in (sim, ap))


def test_segments_of_known_stamps():
    def jitter(k):  # every other answer 4 µs longer
        return 4.0 * (k % 2)

    sim, ap = _stamps(40, jitter)
    out = tl.segments(sim, ap)
    assert len(out["period"]) == 19  # the second half (steps 20..38), each step with the next one's start
    for name, us in SEGMENTS_US.items():
        expected = us + (np.mean([jitter(k) for k in range(20, 39)]) if name == "autopilot_answer" else 0.0)
        assert np.mean(out[name]) == pytest.approx(expected, abs=1e-6), name
    parts = ("sim_to_autopilot", "autopilot_answer", "answer_to_sim", "sim_step")
    np.testing.assert_allclose(out["period"], sum(out[p] for p in parts))


def test_a_step_with_its_stamps_out_of_order_is_left_out():
    sim, ap = _stamps(40)
    late = np.flatnonzero(ap[:, 1] == tl.AP_RECEIVED)[30]
    ap[late, 0] += 10**6  # the autopilot "received" this step's datagram after the sim had its answer
    assert len(tl.segments(sim, ap)["period"]) == 18


def test_trace_lockstep_runs_against_real_daemons():
    done = subprocess.run([sys.executable, str(BENCHMARKS / "trace_lockstep.py"), "--wall-s", "1.5", "--spin-us",
                           "200"], capture_output=True, text=True, timeout=180)
    assert done.returncode == 0, done.stderr
    rows = {r["metric"]: r for r in map(json.loads, done.stdout.splitlines())}
    assert rows["trace_lockstep_speed_x_spin200us"]["value"] > 1.0
    period = rows["trace_period_us_spin200us"]
    assert period["steps"] > 200
    parts = sum(rows[f"trace_{p}_us_spin200us"]["mean"]
                for p in ("sim_to_autopilot", "autopilot_answer", "answer_to_sim", "sim_step"))
    assert parts == pytest.approx(period["mean"], abs=0.3)  # the four segments make up the period (means rounded)
    for name in ("sim_sendto", "autopilot_sendto", "autopilot_after_answer"):
        assert 0.0 < rows[f"trace_{name}_us_spin200us"]["value"] < period["p90"] * 10


def test_run_all_names_a_failed_script_and_exits_1(tmp_path, capsys):
    import run_all

    ok, broken = tmp_path / "ok.py", tmp_path / "broken.py"
    ok.write_text('print(\'{"metric": "m_ok", "value": 1.5, "unit": "x"}\')\n')
    broken.write_text('print(\'{"metric": "m_partial", "value": 2, "unit": "x"}\')\nraise SystemExit("no ceiling")\n')
    assert run_all.main([str(ok), str(broken)]) == 1
    out, err = capsys.readouterr()
    summary = json.loads(out.splitlines()[-1])
    assert summary["metrics"] == {"m_ok": 1.5, "m_partial": 2} and summary["failed"] == [str(broken)]
    assert "no ceiling" in err
    assert run_all.main([str(ok)]) == 0
