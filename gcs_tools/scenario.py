"""`tri-gcs scenario run`: start tri-sim and tri-autopilot, fly the scenario over MAVLink, report.

Each controller the scenario lists is one run with its own processes on free ports; the
faults are injected over MAVLink, exactly as a user could from a GCS: sent ahead, each with
SIM_FLT_AT_S set to its sim time, at which the sim applies it.
Processes are always reaped: on success, on error and on Ctrl-C.
"""
from __future__ import annotations

import json
import math
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

from autopilot.control import AttitudeSetpoint, load_profile, make_controller
from autopilot.daemon import DEFAULT_SPIN_US
from autopilot.flight_stack import FlightStack
from autopilot.params import Settings
from sim.faults import FaultSet
from sim.inprocess import closed_loop, mahony_measure
from sim.scenario import Scenario, load_scenario
from sim.world import World

from . import inject
from .connection import GcsClient, GcsError
from .flight import fly_mission
from .flight_inprocess import fly_mission_inprocess
from .forker import die_with_parent, shared_forker
from .log import LOG_RATE_HZ, LOG_STREAMS, QUIET_STREAMS, TelemetryLogger, prepare  # noqa: F401 (also from here)
from .report import RunData, build_report, report_runs, scenario_plan


INJECTION_SIM_PARAMS = ("SIM_SRV_STK_EN", "SIM_SRV_STK_DEG", "SIM_MOT_LOSS_F", "SIM_FLT_AT_S")


PORT_RETRIES = 3  # a sim port taken by someone else between its choice and the sim's bind: tried again this often


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _console_script(name: str) -> list[str]:
    """The installed console script, or the module run by this interpreter (works from a checkout)."""
    found = shutil.which(name, path=os.pathsep.join([str(Path(sys.executable).parent), os.environ.get("PATH", "")]))
    if found:
        return [found]
    module = {"tri-sim": "sim.cli", "tri-autopilot": "autopilot.cli"}[name]
    return [sys.executable, "-m", module]


@dataclass
class SitlProcesses:
    """A tri-sim + tri-autopilot pair in lockstep on free ports, talking to one udpin GCS port."""

    airframe: str = "tri1"  # the daemons' own defaults
    plant: str = "stand"
    controller: str = "ftc_wls"
    estimator: str = "mahony"
    scenario_path: Path | None = None
    seed: int = 0
    params: dict = field(default_factory=dict)
    log_dir: Path | None = None
    extra_gcs: list[str] = field(default_factory=list)
    spin_us: float = DEFAULT_SPIN_US
    batched: bool = False  # the GCS endpoint's telemetry batched: only for a tri-gcs client (GcsClient)
    fork: bool = True  # forked by this process's warm daemon forker (`forker`) where it runs, else started fresh
    client: bool = False  # `gcs_client`: a GcsClient whose socket holds the GCS port before the daemons start

    def start(self) -> "SitlProcesses":
        # the forker ready before any port is chosen: a port's choice and its bind stay milliseconds apart
        self._forker = shared_forker() if self.fork else None
        self.gcs_client: GcsClient | None = None
        try:
            if self.client:  # bound first, on a port the kernel picks and no other socket may share (`GcsClient`)
                self.gcs_client = GcsClient("udpin:127.0.0.1:0")
                self.gcs_port = self.gcs_client.conn.port.getsockname()[1]
            else:  # for a client that binds the endpoint itself (MAVProxy, MAVSDK): a port free a moment ago
                self.gcs_port = free_udp_port()
            self.log_dir = Path(self.log_dir) if self.log_dir else None
            self._scratch = Path(tempfile.mkdtemp(prefix="tri_sitl_"))  # storage, and the logs unless log_dir
            self._launch()
        except BaseException:  # nothing left behind: a daemon already started, the socket, the scratch folder
            self.stop()
            raise
        return self

    def _launch(self) -> None:
        """Both daemons, the sim on a port free a moment ago (`wait_ready` tries another if it was taken since)."""
        self.sim_port = free_udp_port()
        sim_args = ["--plant", self.plant, "--airframe", self.airframe, "--bind", f"127.0.0.1:{self.sim_port}",
                   "--lockstep", "--seed", str(self.seed), "--spin-us", str(self.spin_us)]
        if self.scenario_path:
            sim_args += ["--scenario", str(self.scenario_path)]
        ap_args = ["--sim", f"127.0.0.1:{self.sim_port}",
                  "--gcs-batched" if self.batched else "--gcs", f"udpout:127.0.0.1:{self.gcs_port}",
                  "--controller", self.controller,
                  "--airframe", self.airframe, "--estimator", self.estimator, "--lockstep",
                  "--spin-us", str(self.spin_us)]
        for endpoint in self.extra_gcs:
            ap_args += ["--gcs", endpoint]
        for name, value in self.params.items():  # the sim's own parameters go to the sim, as a GCS's would
            (sim_args if name.startswith("SIM_") else ap_args).extend(["--param", f"{name}={value}"])
        self.outputs = []
        self.procs = []
        folder = self.log_dir or self._scratch
        folder.mkdir(parents=True, exist_ok=True)
        self.log_paths = [folder / f"{self.controller}_{name}.log" for name in ("sim", "autopilot")]
        ap_args += ["--storage", str(self._scratch / "storage")]  # each run starts from the defaults
        for name, path, args in zip(("tri-sim", "tri-autopilot"), self.log_paths, (sim_args, ap_args)):
            if self._forker is not None:
                try:
                    self.procs.append(self._forker.start(name, args, path))
                    continue
                except (OSError, RuntimeError):  # the forker is gone: this pair starts fresh
                    self._forker = None
            out = open(path, "w")
            self.outputs.append(out)
            self.procs.append(subprocess.Popen([*_console_script(name), *args], stdout=out, stderr=subprocess.STDOUT,
                                               stdin=subprocess.DEVNULL, start_new_session=True,
                                               preexec_fn=die_with_parent))

    def wait_ready(self, client: GcsClient, timeout_s: float = 20.0):
        """The autopilot's first heartbeat; a daemon that exits first is reported at once, with its reason. A sim
        whose port was taken between `free_udp_port` and its bind (another process's socket got it) is started
        again, with the autopilot, on another port, up to PORT_RETRIES times."""
        deadline = time.monotonic() + timeout_s
        retries = 0
        while True:
            failure = self.exit_report()
            if failure and retries < PORT_RETRIES and f"cannot listen on 127.0.0.1:{self.sim_port}" in failure:
                retries += 1
                self._stop_daemons()
                self._launch()
                continue
            if failure:
                raise GcsError(failure)
            try:
                return client.wait_heartbeat(min(0.25, max(0.01, deadline - time.monotonic())))
            except GcsError:
                if time.monotonic() >= deadline:
                    raise GcsError(f"no heartbeat from tri-autopilot within {timeout_s:g} s (both processes running; "
                                   f"output in {', '.join(map(str, self.log_paths))})") from None

    def exit_report(self) -> str | None:
        """'tri-autopilot exited with status 2: tri-autopilot: error: …' for the first daemon that has ended."""
        for name, proc, path in zip(("tri-sim", "tri-autopilot"), self.procs, self.log_paths):
            code = proc.poll()
            if code is None:
                continue
            lines = [ln.strip() for ln in path.read_text(errors="replace").splitlines() if ln.strip()]
            errors = [ln for ln in lines if "error" in ln.lower()] or lines[-1:] or ["(no output)"]
            return f"{name} exited with status {code} at start-up: {errors[-1]}"
        return None

    @property
    def gcs_endpoint(self) -> str:
        return f"udpin:127.0.0.1:{self.gcs_port}"

    def alive(self) -> bool:
        return all(p.poll() is None for p in self.procs)

    def stop(self) -> None:
        self._stop_daemons()
        if getattr(self, "gcs_client", None) is not None:
            self.gcs_client.close()
            self.gcs_client = None
        if getattr(self, "_scratch", None):
            shutil.rmtree(self._scratch, ignore_errors=True)

    def _stop_daemons(self) -> None:
        for p in getattr(self, "procs", []):
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
        for p in getattr(self, "procs", []):
            try:
                p.wait(timeout=5)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait()
        for out in getattr(self, "outputs", []):
            out.close()

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.stop()


def fly(client: GcsClient, sc: Scenario, progress=None, wall_timeout_s: float | None = None) -> float:
    """Arm, send the faults ahead for their sim times, follow the set-point schedule; returns sim speed ×."""
    _, reason = client.param_set("SYS_FAILURE_EN", 1)
    if reason:
        raise GcsError(f"SYS_FAILURE_EN refused: {reason}")
    armed = client.arm_when_ready()
    if not armed.accepted:
        raise GcsError(f"arming refused: {armed.describe()}")
    setpoints = sorted(sc.setpoints, key=lambda sp: sp["t_s"])
    inject.schedule(client, sc.faults)
    start_wall, start_sim = time.monotonic(), client.sim_time_s
    deadline = time.monotonic() + (wall_timeout_s or max(120.0, sc.duration_s * 5))
    next_report = 0.0
    while client.sim_time_s < sc.duration_s:
        if time.monotonic() > deadline:
            raise GcsError(f"scenario did not reach t={sc.duration_s:g}s (at {client.sim_time_s:.2f}s)")
        client.pump(0.05)
        while setpoints and client.sim_time_s >= setpoints[0]["t_s"]:
            for name, value in zip(("SP_ROLL_DEG", "SP_PITCH_DEG", "SP_YAW_DEG"), setpoints.pop(0)["eta_deg"]):
                client.param_set(name, value)
        if progress and client.sim_time_s >= next_report:
            progress(client.sim_time_s)
            next_report = client.sim_time_s + 5.0
    wall = time.monotonic() - start_wall
    client.arm(False)
    return (client.sim_time_s - start_sim) / wall if wall > 0 else 0.0


def _run_controllers(sc: Scenario, out_dir: Path, controllers: list[str], log,
                     tag: str = "") -> tuple[dict, list, dict]:
    """Logs, sim speeds, and for a mission per run the (sim time, seq) of every MISSION_ITEM_REACHED."""
    logs, speeds, items_reached = {}, [], {}
    for controller in controllers:
        log(f"[{sc.name}{tag}] {controller}: starting tri-sim ({sc.plant}, {sc.airframe}) and tri-autopilot")
        params = dict(sc.params)
        if sc.thrust_n is not None:
            params["THR_HOVER_N"] = sc.thrust_n
        sitl = SitlProcesses(sc.airframe, sc.plant, controller, sc.estimator, sc.path, sc.seed, params, out_dir,
                             batched=True, client=True)
        mcap_path = out_dir / f"{controller}.mcap"
        with sitl:
            client = sitl.gcs_client
            logger = TelemetryLogger(mcap_path, out_dir / f"{controller}.tlog")
            try:
                sitl.wait_ready(client)
                prepare(client)
                client.batch_listeners.append(logger.log_batch)

                def progress(t):
                    log(f"[{sc.name}{tag}] {controller}: t={t:5.1f}s / {sc.duration_s:g}s")
                if sc.has_mission:
                    items_reached[controller] = []
                    speed = fly_mission(client, sc, items_reached[controller], progress=progress)
                else:
                    speed = fly(client, sc, progress=progress)
            finally:
                logger.close()
        speeds.append(speed)
        logs[controller] = mcap_path
        log(f"[{sc.name}{tag}] {controller}: done at {speed:.1f}x real time, {logger.count} messages -> {mcap_path}")
    return logs, speeds, items_reached


def run_scenario(path: str | Path, out_dir: str | Path, controllers: list[str] | None = None, log=print,
                 inprocess: bool = False) -> dict:
    """`inprocess`: no processes, no sockets — the same plant, law and faults in one Python loop,
    several times faster, for sweeps; the default flies everything over MAVLink/UDP."""
    sc = load_scenario(path)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    controllers = controllers or sc.controllers
    if sc.sweep:
        return run_sweep(sc, out_dir, controllers, log, inprocess)
    report = _report_case(sc, out_dir, controllers, log, sc.name, inprocess)
    log(f"[{sc.name}] report: {out_dir / 'report.md'}")
    return report


def _report_case(sc: Scenario, out_dir: Path, controllers: list[str], log, title: str, inprocess: bool,
                 tag: str = "", flown: dict | None = None) -> dict:
    """`flown`: in-process results already computed (controller -> (RunData, speed)), e.g. by a pool."""
    plan = scenario_plan(sc)
    if inprocess:
        flown = flown or {c: fly_inprocess(sc, c) for c in controllers}
        for controller, (_, speed) in flown.items():
            log(f"[{sc.name}{tag}] {controller}: in-process at {speed:.1f}x real time")
        runs = [flown[c][0] for c in controllers]
        speed = round(min(flown[c][1] for c in controllers), 2)
        return report_runs(runs, out_dir, title, sc.fault_time_s, speed, sc.description, sc.reference,
                           sc.pre_fault_from_s, plan)
    logs, speeds, items_reached = _run_controllers(sc, out_dir, controllers, log, tag)
    return build_report(logs, out_dir, title, sc.fault_time_s, round(min(speeds), 2), sc.description, sc.reference,
                        sc.pre_fault_from_s, plan, items_reached)


def inprocess_setup(sc: Scenario):
    """What an in-process run is made of: the controller's profile, its parameter registry with [params]
    applied, the vehicle's World with the scenario's faults (injected ones at their times), and the
    flight stack the registry is bound to."""
    profile = load_profile(sc.airframe)  # the controller's (parameters apply here) …
    plant = load_profile(sc.airframe).airframe  # … and the vehicle's own, as in SITL
    thrust = sc.thrust_n if sc.thrust_n is not None else round(plant.hover_thrust_n, 3)
    stack = FlightStack(profile, Settings(hover_thrust_n=thrust))
    registry = stack.make_registry()
    for name, value in sc.params.items():
        if name in INJECTION_SIM_PARAMS:
            continue  # they shape a live MAV_CMD_INJECT_FAILURE; in-process faults carry their own angle/factor
        if name.startswith("SIM_"):
            raise GcsError(f"{sc.name}: [params] {name} is a simulator parameter, not applied in-process; "
                           "run without --inprocess")
        registry.set(name, float(value))
    faults = FaultSet(sc.make_sim_faults())
    for f in sc.faults:
        if f.kind == "clear":
            for earlier in faults.faults:
                if earlier.start_s <= f.t_s and (earlier.end_s is None or earlier.end_s > f.t_s):
                    earlier.end_s = f.t_s
        else:
            faults.add(f.to_fault())
    return profile, registry, World(plant, sc.world_config(), sc.make_disturbance(), faults), stack


def fly_inprocess(sc: Scenario, controller: str, compiled: bool = True) -> tuple[RunData, float]:
    """The scenario without processes: faults enter the plant at their times, the law never sees them.
    A mission scenario flies the whole autopilot (gcs_tools.flight_inprocess). `compiled`: runs of steps in one compiled
    call each where they can (the same run, bit for bit); False, every step through the Python path."""
    if sc.has_mission:
        return fly_mission_inprocess(sc, controller, compiled)
    profile, registry, world, _ = inprocess_setup(sc)
    measure = mahony_measure() if sc.estimator == "mahony" else None
    made: dict = {}

    def setpoint(t):  # the schedule is piecewise constant: one set-point object per entry
        eta_deg = sc.setpoint_deg_at(t)
        sp = made.get(eta_deg)
        if sp is None:
            sp = made[eta_deg] = AttitudeSetpoint(tuple(math.radians(a) for a in eta_deg),
                                                  thrust_n=registry.settings.hover_thrust_n)
        return sp

    setpoint.holds_until = sc.setpoint_holds_until  # `closed_loop` need not ask it step by step
    started = time.perf_counter()
    trace = closed_loop(world, make_controller(controller, profile), setpoint, sc.duration_s,
                        diverge_deg=float("inf"), measure=measure, compiled=compiled)
    speed = trace.t_s[-1] / (time.perf_counter() - started)
    series = {"forces_n": (trace.t_s, trace.forces_n), "tilt_cmd": (trace.t_s, trace.tilt_cmd_deg),
              "sim_tilt": (trace.t_s, trace.servo_deg), "lambda1": (trace.t_s, trace.lambda_hat[:, 0]),
              "lambda2": (trace.t_s, trace.lambda_hat[:, 1])}
    first = next((f for f in sc.faults if f.kind == "servo_stuck"), None)
    run = RunData(controller, trace.t_s, trace.eta_deg, trace.eta_d_deg, "in-process sim truth", series,
                  first.t_s if first else None, first.angle_deg if first else None)
    return run, speed


def run_sweep(sc: Scenario, out_dir: Path, controllers: list[str], log, inprocess: bool = False) -> dict:
    """One full report per case in DIR/case_NN/, and a summary table of all of them."""
    rows, speeds = [], []
    cases = []
    for case in sc.sweep_cases():
        case_sc = sc.with_case(case)
        case_sc.description = ""
        cases.append((case, case_sc))
    flown = [None] * len(cases)
    if inprocess:  # independent runs: one per core
        with ProcessPoolExecutor(max_workers=os.cpu_count() or 1) as pool:
            jobs = [{c: pool.submit(fly_inprocess, case_sc, c) for c in controllers} for _, case_sc in cases]
            flown = [{c: job.result() for c, job in case_jobs.items()} for case_jobs in jobs]
    for i, (case, case_sc) in enumerate(cases):
        report = _report_case(case_sc, out_dir / f"case_{i:02d}", controllers, log, f"{sc.name} {case}", inprocess,
                              tag=f" {case}", flown=flown[i])
        speeds.append(report["sim_speed_x"])
        for controller, result in report["runs"].items():
            rows.append({**case, "controller": controller, "dir": f"case_{i:02d}", "diverged": result["diverged"],
                         "diverged_at_s": result["diverged_at_s"], "outcome": result["outcome"],
                         "post_fault": result["post_fault"]})
    summary = {"scenario": sc.name, "sweep": rows, "sim_speed_x": round(min(speeds), 2)}
    (out_dir / "report.json").write_text(json.dumps(summary, indent=2))
    (out_dir / "report.md").write_text(sweep_markdown(sc, rows))
    log(f"[{sc.name}] sweep report: {out_dir / 'report.md'}")
    return summary


def sweep_markdown(sc: Scenario, rows: list[dict]) -> str:
    keys = list(sc.sweep)
    lines = [f"# {sc.name}: sweep", "", sc.description.strip(), "",
             "| " + " | ".join(keys) + " | controller | what happened | post-fault max \\|error\\| roll / pitch / yaw "
             "(deg, until a divergence) |",
             "|" + "---|" * (len(keys) + 3)]
    for r in rows:
        m = r["post_fault"]["max_abs_deg"]
        values = " / ".join("—" if v is None else f"{v:.3f}" for v in m)
        lines.append("| " + " | ".join(str(r[k]) for k in keys) + f" | {r['controller']} | {r['outcome']} | {values} |")
    return "\n".join(lines) + "\n"
