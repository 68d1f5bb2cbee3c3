"""SITL testing for users: a pytest plugin (`tri_sitl`, `tri_sitl_factory`) and the `Sitl` handle.

    def test_pitch_holds_after_stuck_servo(tri_sitl):
        tri_sitl.arm()
        tri_sitl.run_for(5.0)
        tri_sitl.inject_servo_stuck(angle_deg=-5.0)
        tri_sitl.assert_attitude_within((1.0, 1.0, 3.0), for_s=20.0)

Every wait is in sim time (lockstep), so a test means the same on a slow CI machine.
On failure the logs (MCAP and .tlog) and both processes' output are kept and their paths printed.
"""
from __future__ import annotations

import math
import shutil
import tempfile
from pathlib import Path

import numpy as np
import pytest

from autopilot.control.model import quat_to_euler
from autopilot.control.profiles import load_profile
from sim.scenario import load_scenario

from . import forker, inject
from .connection import GcsClient, GcsError, mav
from .log import TlogRecorder, mcap_from_tlog
from .scenario import SitlProcesses, prepare


DEFAULT_SCENARIO = "paper_table1"  # the paper's world: ρ(t), J × 1.1, sensor noise — a fault shows on it


class Sitl:
    """One tri-sim + tri-autopilot pair in lockstep, driven over MAVLink by pymavlink.

    The world (disturbance, noise, model mismatch) comes from `scenario` (a shipped name or a TOML
    path; None = the daemons' own defaults); airframe, plant, controller, estimator, seed and
    parameters default to the scenario's and can each be overridden.
    """

    def __init__(self, log_dir: Path, scenario: str | Path | None = DEFAULT_SCENARIO, airframe: str | None = None,
                 plant: str | None = None, controller: str | None = None, estimator: str | None = None,
                 seed: int | None = None, params: dict | None = None, telemetry_hz: float = 100.0):
        self.log_dir = Path(log_dir)
        sc = load_scenario(scenario) if scenario else None
        airframe = airframe or (sc.airframe if sc else "tri1")
        profile = load_profile(airframe)
        controller = controller or (sc.controllers[0] if sc else profile.defaults.controller)
        self.processes = SitlProcesses(
            airframe, plant or (sc.plant if sc else "stand"), controller,
            estimator or (sc.estimator if sc else profile.defaults.estimator), sc.path if sc else None,
            seed if seed is not None else (sc.seed if sc else 0), {**(sc.params if sc else {}), **(params or {})},
            self.log_dir, batched=True, client=True)
        self.telemetry_hz = telemetry_hz
        self.mcap_path = self.log_dir / f"{controller}.mcap"
        self.tlog_path = self.log_dir / f"{controller}.tlog"
        self._samples: dict[str, list] = {"truth": [], "estimate": []}
        self.client: GcsClient | None = None
        self.recorder: TlogRecorder | None = None
        self._mcap_count: int | None = None  # messages in the MCAP last written

    # --- lifecycle -----------------------------------------------------------------------------
    def start(self) -> "Sitl":
        self.processes.start()
        self.client = self.processes.gcs_client
        self.processes.wait_ready(self.client)
        prepare(self.client, self.telemetry_hz)
        self.recorder = TlogRecorder(self.tlog_path)
        self.client.listeners.append(self._record)
        self.client.batch_listeners.append(self.recorder.log_batch)
        return self

    def stop(self) -> None:
        if self.recorder:
            self.recorder.close()
        self.processes.stop()  # the daemons, then the client's socket (the GCS port held until they are gone)

    def mcap(self) -> Path:
        """The run's MCAP log, written from its .tlog when asked (what was received until now): a run records the
        .tlog alone, and a passing test, whose logs are deleted, never pays for the MCAP (issue 12)."""
        if self.recorder is not None and self._mcap_count != self.recorder.count:
            self.recorder.flush()
            mcap_from_tlog(self.tlog_path, self.mcap_path)
            self._mcap_count = self.recorder.count
        return self.mcap_path

    @property
    def output_paths(self) -> list[Path]:
        """The logs a failed test keeps (the MCAP is written at the fixture's teardown)."""
        return [self.mcap_path, self.tlog_path, *self._daemon_logs()]

    def _daemon_logs(self) -> list[Path]:
        return sorted(self.log_dir.glob("*.log"))

    def _logs(self) -> str:
        """The logs, as a failure names them before the MCAP exists."""
        return ", ".join([str(self.tlog_path), f"{self.mcap_path} (from the .tlog: at the tri_sitl fixture's teardown, "
                          "or by Sitl.mcap())", *map(str, self._daemon_logs())])

    def _record(self, msg) -> None:
        kind = msg.get_type()
        if kind == "HIL_STATE_QUATERNION":
            eta = quat_to_euler(msg.attitude_quaternion)
            self._samples["truth"].append((msg.time_usec / 1e6, *map(math.degrees, eta)))
        elif kind == "ATTITUDE":
            self._samples["estimate"].append((msg.time_boot_ms / 1e3, math.degrees(msg.roll),
                                              math.degrees(msg.pitch), math.degrees(msg.yaw)))

    # --- time ----------------------------------------------------------------------------------
    @property
    def sim_time_s(self) -> float:
        return self.client.sim_time_s

    def run_for(self, sim_s: float) -> None:
        """Let the simulation advance by sim_s seconds of sim time."""
        target = self.sim_time_s + sim_s
        if not self.client.wait_sim_time(target, timeout_s=30.0 + 5.0 * sim_s):
            raise GcsError(f"simulation stalled at t={self.sim_time_s:.3f}s before reaching {target:.3f}s "
                           f"(processes alive: {self.processes.alive()})")

    # --- actions -------------------------------------------------------------------------------
    def arm(self) -> None:
        result = self.client.arm_when_ready()
        if not result.accepted:
            raise GcsError(f"arming refused: {result.describe()}")

    def disarm(self) -> None:
        self.client.arm(False)

    @property
    def armed(self) -> bool:
        """From the latest HEARTBEAT (the autopilot sends one at once when the state changes)."""
        hb = self.client.latest.get("HEARTBEAT")
        return bool(hb and hb.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED)

    def set_param(self, name: str, value: float) -> float:
        echoed, reason = self.client.param_set(name, value)
        if reason:
            raise GcsError(f"{name}={value:g} refused: {reason}")
        return echoed

    def get_param(self, name: str) -> float:
        return self.client.param_get(name)

    def _failure_injection(self) -> None:
        if self.client.param_get("SYS_FAILURE_EN") != 1:
            self.set_param("SYS_FAILURE_EN", 1)

    def _inject(self, what: str, send, at_s: float | None) -> None:
        """`send()`'s injection now, or from sim time `at_s` (SIM_FLT_AT_S): to the step, however far the
        lockstep has run ahead of this client's view of its clock."""
        self._failure_injection()
        result = send() if at_s is None else inject.at(self.client, at_s, send)
        if result != mav.MAV_RESULT_ACCEPTED:
            raise GcsError(f"{what} refused: MAV_RESULT {result}")

    def inject_servo_stuck(self, angle_deg: float | None = None, instance: int = 1, at_s: float | None = None) -> None:
        self._inject("servo-stuck injection", lambda: inject.servo_stuck(self.client, instance, angle_deg), at_s)

    def inject_motor_loss(self, instance: int, factor: float = 0.0, at_s: float | None = None) -> None:
        self._inject("motor-loss injection", lambda: inject.motor_loss(self.client, instance, factor), at_s)

    def clear_faults(self, at_s: float | None = None) -> None:
        self._inject("clearing faults", lambda: inject.clear(self.client), at_s)

    def set_attitude_target(self, roll_deg: float = 0.0, pitch_deg: float = 0.0, yaw_deg: float = 0.0) -> None:
        """Attitude set-point via the SP_* parameters (the same registry SET_ATTITUDE_TARGET writes)."""
        for name, value in zip(("SP_ROLL_DEG", "SP_PITCH_DEG", "SP_YAW_DEG"), (roll_deg, pitch_deg, yaw_deg)):
            self.set_param(name, value)
        self._target = (roll_deg, pitch_deg, yaw_deg)

    # --- telemetry and assertions ------------------------------------------------------------------
    def telemetry(self, source: str = "truth") -> dict[str, np.ndarray]:
        """What was received so far: t_s and roll/pitch/yaw in degrees ('truth' or 'estimate')."""
        a = np.array(self._samples[source]) if self._samples[source] else np.zeros((0, 4))
        return {"t_s": a[:, 0], "roll_deg": a[:, 1], "pitch_deg": a[:, 2], "yaw_deg": a[:, 3]}

    def _errors_since(self, t0: float, target) -> tuple[np.ndarray, np.ndarray]:
        tel = self.telemetry()
        keep = tel["t_s"] >= t0
        eta = np.stack([tel["roll_deg"], tel["pitch_deg"], tel["yaw_deg"]], axis=1)[keep]
        err = eta - np.array(target)
        err[:, 2] = (err[:, 2] + 180.0) % 360.0 - 180.0
        return tel["t_s"][keep], err

    def wait_attitude(self, roll_deg: float = 0.0, pitch_deg: float = 0.0, yaw_deg: float = 0.0,
                      tol_deg: float = 1.0, within_s: float = 10.0) -> float:
        """Wait (sim time) until every axis is within tol_deg of the target; returns that sim time."""
        start = self.sim_time_s
        target = (roll_deg, pitch_deg, yaw_deg)
        while self.sim_time_s < start + within_s:
            self.run_for(min(0.1, start + within_s - self.sim_time_s) or 0.1)
            t, err = self._errors_since(start, target)
            inside = np.abs(err).max(axis=1) <= tol_deg
            if inside.any():
                return float(t[np.argmax(inside)])
        t, err = self._errors_since(start, target)
        closest = np.abs(err).min(axis=0) if len(err) else [float("nan")] * 3
        raise AssertionError(f"attitude did not reach {target} ± {tol_deg}° within {within_s:g} s of sim time; "
                             f"closest |error| per axis {np.round(closest, 3).tolist()}°. Logs: "
                             + self._logs())

    def assert_attitude_within(self, bounds_deg, for_s: float, target_deg=None) -> None:
        """Run for `for_s` sim seconds; every sample's |error| per axis must stay within bounds_deg."""
        target = target_deg if target_deg is not None else getattr(self, "_target", (0.0, 0.0, 0.0))
        start = self.sim_time_s
        self.run_for(for_s)
        t, err = self._errors_since(start, target)
        if len(err) == 0:
            raise AssertionError("no attitude telemetry received")
        bounds = np.broadcast_to(np.asarray(bounds_deg, dtype=float), (3,))
        excess = np.abs(err) / bounds
        k, axis = np.unravel_index(np.argmax(excess), excess.shape)
        if excess[k, axis] > 1.0:
            name = ("roll", "pitch", "yaw")[axis]
            worst = np.abs(err).max(axis=0)
            raise AssertionError(
                f"{name} error {err[k, axis]:+.3f}° at sim t={t[k]:.3f}s exceeds ±{bounds[axis]:g}° "
                f"(worst sample of {len(err)} over {for_s:g} s; max |error| roll {worst[0]:.3f}°, pitch "
                f"{worst[1]:.3f}°, yaw {worst[2]:.3f}°; controller {self.processes.controller}"
                f"{'' if self.armed else '; the vehicle is NOT armed: call arm() first'}). Logs: "
                + self._logs())


# --- the pytest plugin ------------------------------------------------------------------------------
@pytest.hookimpl(hookwrapper=True, tryfirst=True)
def pytest_runtest_makereport(item, call):
    outcome = yield
    report = outcome.get_result()
    setattr(item, f"_tri_rep_{report.when}", report)


def pytest_collection_finish(session):
    """A session that will start SITL pairs starts the daemon forker now, so that it loads during the tests
    before the first of them (`forker.prestart`)."""
    if any({"tri_sitl", "tri_sitl_factory"} & set(getattr(item, "fixturenames", ())) for item in session.items):
        forker.prestart()


def pytest_addoption(parser):
    group = parser.getgroup("tri_sitl", "tri-ftc SITL fixtures")
    group.addoption("--tri-controller", default=None, metavar="NAME",
                    help="run every tri_sitl test with this controller (ftc, smc, ftc_wls, ftc_relaxed) unless it names one")


@pytest.fixture
def tri_sitl_factory(request):
    """Start `Sitl`s with custom scenario, airframe, plant, controller, estimator, seed, params."""
    handles: list[Sitl] = []
    base = Path(tempfile.mkdtemp(prefix=f"tri_sitl_{request.node.name[:40]}_"))
    forced_controller = request.config.getoption("--tri-controller")

    def make(**kwargs) -> Sitl:
        if forced_controller and kwargs.get("controller") is None:
            kwargs["controller"] = forced_controller
        handle = Sitl(base / f"run{len(handles)}", **kwargs)
        handles.append(handle)
        try:
            return handle.start()
        except BaseException:
            handle.stop()
            raise

    yield make
    for handle in handles:
        handle.stop()
    failed = any(getattr(getattr(request.node, f"_tri_rep_{w}", None), "failed", False)
                 for w in ("setup", "call"))
    if failed:
        for handle in handles:
            try:
                handle.mcap()
            except Exception as exc:  # the test's own failure matters more; its .tlog is kept
                print(f"\ntri_sitl: no MCAP from {handle.tlog_path}: {exc}")
        paths = [str(p) for h in handles for p in h.output_paths if p.exists()]
        print(f"\ntri_sitl: logs kept for the failed test {request.node.nodeid}:\n  " + "\n  ".join(paths))
        request.node.add_report_section("call", "tri_sitl logs", "\n".join(paths))
    else:
        shutil.rmtree(base, ignore_errors=True)


@pytest.fixture
def tri_sitl(tri_sitl_factory) -> Sitl:
    """The paper's experiment world (`paper_table1`: ideal plant, paper airframe, FTC, Mahony estimator,
    disturbance ρ(t), inertia × 1.1, sensor noise), lockstep. `pytest --tri-controller smc` swaps the law."""
    return tri_sitl_factory()
