"""Scenario files (TOML): what a run is. Read by `tri-sim --scenario` and `tri-gcs scenario run`.

```toml
name = "paper_table1"
airframe = "paper"             # or tri1, or a path
plant = "ideal"                # ideal | stand | free
controllers = ["ftc", "smc"]   # each one is a separate run
estimator = "truth"            # truth | mahony
duration_s = 60.0
fault_time_s = 30.0            # where the report splits pre/post fault
seed = 1
thrust_n = 11.77               # collective for smc / ftc_wls (default m g)

[world]                        # the plant's truth differs from the controller's profile
inertia_scale = [1.1, 1.1, 1.1]
initial_eta_deg = [0, 0, 0]

[noise]                        # HIL_SENSOR noise, 1σ
gyro_rad_s = 0.002
accel_m_s2 = 0.05
mag_gauss = 0.002
delay_steps = 0

[disturbance]                  # ρ(t), rad/s²
sines = [{amplitude = [0.2, 0.2, 0.1], freq_hz = 0.5}]
random_std = [0.05, 0.05, 0.05]
random_corr_s = 0.5

[[setpoints]]                  # attitude schedule (held until the next entry)
t_s = 0.0
eta_deg = [0, 0, 0]

[[faults]]                     # injected over MAVLink by tri-gcs at this sim time
t_s = 30.0
kind = "servo_stuck"           # servo_stuck | motor_loss | motor_off | clear
angle_deg = -2.5

[[sim_faults]]                 # scheduled inside the sim (time-varying faults)
kind = "servo_drift"
start_s = 20.0
rate_deg_s = 0.5

[params]                       # set over MAVLink before the run
FTC_SIG1 = 0.11
```
"""
from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from .disturbances import Disturbance
from .dynamics import PLANTS
from .faults import Fault
from .sensors import SensorNoise
from .world import WorldConfig

INJECTED_KINDS = ("servo_stuck", "motor_loss", "motor_off", "clear")


class ScenarioError(ValueError):
    pass


@dataclass
class InjectedFault:
    t_s: float
    kind: str
    instance: int = 1
    angle_deg: float | None = None
    factor: float = 0.0


@dataclass
class Scenario:
    name: str
    airframe: str = "paper"
    plant: str = "ideal"
    controllers: list[str] = field(default_factory=lambda: ["ftc"])
    estimator: str = "truth"
    duration_s: float = 60.0
    fault_time_s: float | None = None
    seed: int = 0
    thrust_n: float | None = None
    world: dict = field(default_factory=dict)
    noise: dict = field(default_factory=dict)
    disturbance: dict = field(default_factory=dict)
    setpoints: list[dict] = field(default_factory=list)
    faults: list[InjectedFault] = field(default_factory=list)
    sim_faults: list[dict] = field(default_factory=list)
    params: dict = field(default_factory=dict)
    description: str = ""
    sweep: dict = field(default_factory=dict)  # stuck_angle_deg = [...], fault_time_s = [...]
    path: Path | None = None

    def sweep_cases(self) -> list[dict]:
        """Every combination of the [sweep] lists (one empty case when there is no sweep)."""
        cases = [{}]
        for key, values in self.sweep.items():
            cases = [{**c, key: v} for c in cases for v in values]
        return cases

    def with_case(self, case: dict) -> "Scenario":
        """This scenario with a sweep case applied to its first servo fault."""
        import copy

        sc = copy.deepcopy(self)
        stuck = [f for f in sc.faults if f.kind == "servo_stuck"]
        if "stuck_angle_deg" in case:
            stuck[0].angle_deg = float(case["stuck_angle_deg"])
        if "fault_time_s" in case:
            stuck[0].t_s = float(case["fault_time_s"])
            sc.fault_time_s = float(case["fault_time_s"])
        return sc

    def world_config(self, seed: int | None = None) -> WorldConfig:
        w = self.world
        return WorldConfig(
            plant=self.plant,
            inertia_scale=tuple(w.get("inertia_scale", (1.0, 1.0, 1.0))),
            initial_eta_deg=tuple(w.get("initial_eta_deg", (0.0, 0.0, 0.0))),
            noise=SensorNoise(**self.noise),
            seed=self.seed if seed is None else seed,
        )

    def make_disturbance(self, seed: int | None = None) -> Disturbance:
        d = dict(self.disturbance)
        if "random_std" in d:
            d["random_std"] = tuple(d["random_std"])
        return Disturbance(seed=self.seed if seed is None else seed, **d)

    def make_sim_faults(self) -> list[Fault]:
        return [Fault(**f) for f in self.sim_faults]

    def setpoint_deg_at(self, t_s: float) -> tuple[float, float, float]:
        current = (0.0, 0.0, 0.0)
        for sp in self.setpoints:
            if t_s >= sp["t_s"]:
                current = tuple(sp["eta_deg"])
        return current


_TOP = {"name", "description", "airframe", "plant", "controllers", "estimator", "duration_s", "fault_time_s",
        "seed", "thrust_n", "world", "noise", "disturbance", "setpoints", "faults", "sim_faults", "params", "sweep"}
SWEEP_KEYS = ("stuck_angle_deg", "fault_time_s")


def scenario_from_dict(data: dict, source: str = "<scenario>") -> Scenario:
    unknown = set(data) - _TOP
    if unknown:
        raise ScenarioError(f"{source}: unknown keys {sorted(unknown)}")
    if "name" not in data:
        raise ScenarioError(f"{source}: missing 'name'")
    try:
        faults = [InjectedFault(**f) for f in data.get("faults", [])]
    except TypeError as exc:
        raise ScenarioError(f"{source} [[faults]]: {exc}") from None
    sc = Scenario(
        name=data["name"], airframe=data.get("airframe", "paper"), plant=data.get("plant", "ideal"),
        controllers=list(data.get("controllers", ["ftc"])), estimator=data.get("estimator", "truth"),
        duration_s=float(data.get("duration_s", 60.0)), fault_time_s=data.get("fault_time_s"),
        seed=int(data.get("seed", 0)), thrust_n=data.get("thrust_n"), world=data.get("world", {}),
        noise=data.get("noise", {}), disturbance=data.get("disturbance", {}), setpoints=data.get("setpoints", []),
        faults=faults, sim_faults=data.get("sim_faults", []), params=data.get("params", {}),
        description=data.get("description", ""), sweep=data.get("sweep", {}),
    )
    for key, values in sc.sweep.items():
        if key not in SWEEP_KEYS or not isinstance(values, list) or not values:
            raise ScenarioError(f"{source} [sweep]: '{key}' must be one of {SWEEP_KEYS} with a non-empty list")
    if sc.sweep and not any(f.kind == "servo_stuck" for f in faults):
        raise ScenarioError(f"{source}: a [sweep] needs a servo_stuck entry in [[faults]] to vary")
    if sc.plant not in PLANTS:
        raise ScenarioError(f"{source}: plant must be one of {PLANTS}, got '{sc.plant}'")
    if sc.estimator not in ("truth", "mahony"):
        raise ScenarioError(f"{source}: estimator must be truth or mahony, got '{sc.estimator}'")
    if not (math.isfinite(sc.duration_s) and sc.duration_s > 0):
        raise ScenarioError(f"{source}: duration_s must be positive")
    for f in faults:
        if f.kind not in INJECTED_KINDS:
            raise ScenarioError(f"{source}: fault kind '{f.kind}' is not one of {INJECTED_KINDS}")
    try:  # build once so that errors surface at load time, not mid-run
        sc.world_config()
        sc.make_disturbance()
        sc.make_sim_faults()
    except (TypeError, ValueError) as exc:
        raise ScenarioError(f"{source}: {exc}") from None
    return sc


def load_scenario(path: str | Path) -> Scenario:
    path = Path(path)
    if not path.is_file():
        raise ScenarioError(f"scenario file not found: {path}")
    try:
        data = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{path}: {exc}") from None
    sc = scenario_from_dict(data, str(path))
    sc.path = path
    return sc
