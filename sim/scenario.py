"""Scenario files (TOML): what a run is. Read by `tri-sim --scenario` and `tri-gcs scenario run`.

```toml
name = "paper_table1"
airframe = "paper"             # or tri1, or a path
plant = "ideal"                # ideal | stand | free
controllers = ["ftc", "smc"]   # each one is a separate run
estimator = "truth"            # truth | mahony
duration_s = 60.0
fault_time_s = 30.0            # where the report splits pre/post fault
settle_s = 10.0                # pre-fault window starts here (default: min(10 s, fault_time_s / 2))
reference = "paper_table1"     # only for the paper's run: its Table 1 appears beside ours
seed = 1
thrust_n = 11.77               # collective for smc / ftc_wls (default m g)

[world]                        # the plant's truth differs from the controller's profile
inertia_scale = [1.1, 1.1, 1.1]
mass_scale = 1.0               # the vehicle's mass against the profile's (free plant)
initial_eta_deg = [0, 0, 0]

[noise]                        # HIL_SENSOR noise, 1σ
gyro_rad_s = 0.002
accel_m_s2 = 0.05
mag_gauss = 0.002
delay_steps = 0
baro_hpa = 0.012               # barometer (HIL_SENSOR abs_pressure)
baro_temperature_c = 0.1
gps_pos_m = 0.3                # HIL_GPS: white position noise, random walk (m/√s), velocity noise
gps_walk_m_s = 0.05
gps_vel_m_s = 0.05
gps_delay_steps = 50           # 100 ms latency

[wind]                         # free plant: air velocity NED = mean + seeded OU gusts per axis
mean_ned_m_s = [3.0, 0.0, 0.0] # blowing towards north (from the south)
gust_std_m_s = 1.0
gust_corr_s = 2.0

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

A **flight** scenario (`plant = "free"`, e.g. `airframe = "tri1"`) flies a mission instead of the attitude
schedule: uploaded with the mission protocol, armed, started with MISSION_START, flown until it has landed
and disarmed (or `duration_s` ends). The mission is inline `[[mission]]` items or a QGroundControl plan:

```toml
[flight]                       # wraps the mission; each key only adds what it says
takeoff_alt_m = 10.0           # a NAV_TAKEOFF to this height first (unless the mission starts with one)
cruise_speed_m_s = 3.0         # a DO_CHANGE_SPEED after the takeoff
land = true                    # a NAV_LAND at the last waypoint (unless the mission ends with a land or RTL)

[[mission]]                    # offsets in m about the scenario's home, heights above home
kind = "waypoint"              # takeoff | waypoint | speed | land | rtl
north_m = 20.0
east_m = 0.0
alt_m = 10.0                   # default: the height of the item before (takeoff or waypoint)
hold_s = 0.0                   # waypoint: hold there (default 0: fly through)
acceptance_m = 1.0             # waypoint: acceptance radius (default NAV_ACC_RAD)
# yaw_deg = 90.0               # waypoint: heading there (default: along the track)
# {kind = "takeoff", alt_m = 10}, {kind = "speed", m_s = 3}, {kind = "land"} (here) or
# {kind = "land", north_m = 0, east_m = 0}, {kind = "rtl"}

# or, instead of [[mission]]: a plan file QGroundControl saves (mission.items of type SimpleItem with
# command, frame, params [p1..p4, lat, lon, alt], autoContinue), relative to this file
mission_plan = "square.plan"
```

Both become `MissionItem`s (NAV_TAKEOFF, NAV_WAYPOINT, DO_CHANGE_SPEED, NAV_LAND, NAV_RETURN_TO_LAUNCH in
MAV_FRAME_GLOBAL_RELATIVE_ALT_INT; `Scenario.mission_items()`), checked here with the vehicle's own upload
checks, so a mission it would refuse is refused before anything starts.
"""
from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field, fields
from pathlib import Path

from autopilot.flight.mission import POSITION_COMMANDS, MissionItem, validate_mission
from autopilot.geo import GeoPoint, geodetic_from_ned, ned_from_geodetic
from autopilot.mavio import mav

from .disturbances import Disturbance
from .dynamics import PLANTS
from .faults import Fault, check_servo_angle
from .sensors import SensorNoise
from .wind import WindSpec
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

    def to_fault(self) -> Fault:
        """The plant fault this injection becomes (what the sim does on MAV_CMD_INJECT_FAILURE)."""
        return Fault(self.kind, self.instance, self.t_s, angle_deg=self.angle_deg,
                     factor=0.0 if self.kind == "motor_off" else self.factor)


@dataclass
class Scenario:
    name: str
    airframe: str = "paper"
    plant: str = "ideal"
    controllers: list[str] = field(default_factory=lambda: ["ftc"])
    estimator: str = "truth"
    duration_s: float = 60.0
    fault_time_s: float | None = None
    settle_s: float | None = None  # pre-fault window starts here (default: min(10 s, t_f / 2))
    seed: int = 0
    thrust_n: float | None = None
    reference: str | None = None  # "paper_table1": the report sets the paper's Table 1 beside ours
    world: dict = field(default_factory=dict)
    noise: dict = field(default_factory=dict)
    disturbance: dict = field(default_factory=dict)
    wind: dict = field(default_factory=dict)
    setpoints: list[dict] = field(default_factory=list)
    faults: list[InjectedFault] = field(default_factory=list)
    sim_faults: list[dict] = field(default_factory=list)
    params: dict = field(default_factory=dict)
    description: str = ""
    sweep: dict = field(default_factory=dict)  # stuck_angle_deg = [...], fault_time_s = [...]
    flight: dict = field(default_factory=dict)  # [flight]: takeoff_alt_m, cruise_speed_m_s, land
    mission: list[dict] = field(default_factory=list)  # inline [[mission]] items, friendly form
    mission_plan: str | None = None  # a QGroundControl .plan file (resolved against the scenario's folder)
    path: Path | None = None

    @property
    def has_mission(self) -> bool:
        """A flight scenario: it flies a mission rather than the attitude schedule."""
        return bool(self.flight or self.mission or self.mission_plan)

    def mission_items(self) -> list[MissionItem]:
        """The mission to upload: [[mission]] or the plan file, wrapped by [flight], seq = index."""
        home = self.world_config().home
        body = _plan_file_items(self.mission_plan, home) if self.mission_plan else _inline_items(
            self.mission, home, self.flight.get("takeoff_alt_m"))
        return _wrap_flight(body, self.flight, home)

    @property
    def pre_fault_from_s(self) -> float:
        """Where the pre-fault window starts: after the start-up transient, and never empty."""
        if self.settle_s is not None:
            return self.settle_s
        return min(10.0, 0.5 * self.fault_time_s) if self.fault_time_s is not None else 10.0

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
            mass_scale=float(w.get("mass_scale", 1.0)),
            initial_eta_deg=tuple(w.get("initial_eta_deg", (0.0, 0.0, 0.0))),
            noise=SensorNoise(**self.noise),
            seed=self.seed if seed is None else seed,
            wind=WindSpec(**{k: tuple(v) if isinstance(v, list) else v for k, v in self.wind.items()}),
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

    def setpoint_holds_until(self, t_s: float) -> float:
        """The first time after t_s at which `setpoint_deg_at` may change (inf: it never does)."""
        return min((sp["t_s"] for sp in self.setpoints if sp["t_s"] > t_s), default=math.inf)


SWEEP_KEYS = ("stuck_angle_deg", "fault_time_s")
REFERENCES = ("paper_table1",)  # results a report may set beside ours
# Top-level keys and their types; each table's keys come from the dataclass it fills, so a new
# field is accepted (and type-checked) without touching this list.
_TOP = {"name": "str", "description": "str", "airframe": "str", "plant": "str", "controllers": "list[str]",
        "estimator": "str", "duration_s": "float", "fault_time_s": "float", "settle_s": "float", "seed": "int",
        "thrust_n": "float", "reference": "str", "world": "table", "noise": "table", "disturbance": "table",
        "setpoints": "tables", "faults": "tables", "sim_faults": "tables", "params": "table", "sweep": "table",
        "wind": "table", "flight": "table", "mission": "tables", "mission_plan": "str"}
_FLIGHT = {"takeoff_alt_m": "float", "cruise_speed_m_s": "float", "land": "bool"}
# [[mission]] keys per kind (every item also has `kind`), and the ones it must give
_MISSION_KINDS = {
    "takeoff": ({"alt_m": "float", "north_m": "float", "east_m": "float"}, ()),
    "waypoint": ({"north_m": "float", "east_m": "float", "alt_m": "float", "hold_s": "float", "acceptance_m": "float",
                  "yaw_deg": "float"}, ("north_m", "east_m")),
    "speed": ({"m_s": "float"}, ("m_s",)),
    "land": ({"north_m": "float", "east_m": "float"}, ()),
    "rtl": ({}, ()),
}
MISSION_FRAME = mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
PLAN_MAX_DISTANCE_M = 2000.0  # a plan item farther than this from the scenario's home is a mistake
_WORLD = {"inertia_scale": "tuple[float, float, float]", "mass_scale": "float",
          "initial_eta_deg": "tuple[float, float, float]"}
_SETPOINT = {"t_s": "float", "eta_deg": "tuple[float, float, float]"}
_SINE = {"amplitude": "tuple[float, float, float]", "freq_hz": "float", "phase_rad": "float"}
_STEP = {"t_s": "float", "value": "tuple[float, float, float]"}


def _dataclass_keys(cls, skip=()) -> dict[str, str]:
    return {f.name: str(f.type) for f in fields(cls) if not f.name.startswith("_") and f.name not in skip}


def _check_value(where: str, value, ftype: str) -> None:
    """One TOML value against a type annotation; the error names the key and what was expected."""
    ftype = ftype.replace(" | None", "")
    number = isinstance(value, (int, float)) and not isinstance(value, bool)
    if ftype == "float":
        if not (number and math.isfinite(value)):
            raise ScenarioError(f"{where}: expected a finite number, got {value!r}")
    elif ftype == "int":
        if not (isinstance(value, int) and not isinstance(value, bool)):
            raise ScenarioError(f"{where}: expected an integer, got {value!r}")
    elif ftype == "bool":
        if not isinstance(value, bool):
            raise ScenarioError(f"{where}: expected true or false, got {value!r}")
    elif ftype == "str":
        if not isinstance(value, str):
            raise ScenarioError(f"{where}: expected a string, got {value!r}")
    elif ftype == "list[str]":
        if not (isinstance(value, list) and value and all(isinstance(v, str) for v in value)):
            raise ScenarioError(f"{where}: expected a non-empty list of strings, got {value!r}")
    elif ftype.startswith("tuple["):
        n = ftype.count("float")
        if not (isinstance(value, list) and len(value) == n
                and all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in value)):
            raise ScenarioError(f"{where}: expected a list of {n} finite numbers, got {value!r}")
    elif ftype == "table" and not isinstance(value, dict):
        raise ScenarioError(f"{where}: expected a table, got {value!r}")
    elif ftype in ("tables", "list[dict]") and not (isinstance(value, list) and all(isinstance(v, dict) for v in value)):
        raise ScenarioError(f"{where}: expected an array of tables, got {value!r}")


def _check_table(where: str, table: dict, schema: dict[str, str], required=()) -> None:
    unknown = sorted(set(table) - set(schema))
    if unknown:
        raise ScenarioError(f"{where}: unknown key{'s' if len(unknown) > 1 else ''} {', '.join(map(repr, unknown))}"
                            f" (allowed: {', '.join(sorted(schema))})")
    for key in required:
        if key not in table:
            raise ScenarioError(f"{where}: missing '{key}'")
    for key, value in table.items():
        _check_value(f"{where} {key}", value, schema[key])


def _check_tables(source: str, data: dict) -> None:
    """Every key of every table, before anything is built from them."""
    _check_table(source, data, _TOP, required=("name",))
    tables = {"world": _WORLD, "noise": _dataclass_keys(SensorNoise), "wind": _dataclass_keys(WindSpec),
              "disturbance": _dataclass_keys(Disturbance, skip=("seed",)), "sweep": dict.fromkeys(SWEEP_KEYS, "list")}
    for name, schema in tables.items():
        if name in data:
            _check_table(f"{source} [{name}]", data[name], schema)
    for kind, schema in (("sines", _SINE), ("steps", _STEP)):
        for i, entry in enumerate(data.get("disturbance", {}).get(kind, [])):
            _check_table(f"{source} [disturbance] {kind}[{i}]", entry, schema,
                         required=("amplitude", "freq_hz") if kind == "sines" else ("t_s", "value"))
    arrays = {"setpoints": (_SETPOINT, ("t_s", "eta_deg")), "faults": (_dataclass_keys(InjectedFault), ("t_s", "kind")),
              "sim_faults": (_dataclass_keys(Fault), ("kind",))}
    for name, (schema, required) in arrays.items():
        for i, entry in enumerate(data.get(name, [])):
            _check_table(f"{source} [[{name}]] #{i + 1}", entry, schema, required)
    if "flight" in data:
        _check_table(f"{source} [flight]", data["flight"], _FLIGHT)
    for i, entry in enumerate(data.get("mission", [])):
        where = f"{source} [[mission]] #{i + 1}"
        kind = entry.get("kind")
        if kind not in _MISSION_KINDS:
            raise ScenarioError(f"{where}: kind must be one of {', '.join(_MISSION_KINDS)}, got {kind!r}")
        schema, required = _MISSION_KINDS[kind]
        _check_table(f"{where} ({kind})", entry, {"kind": "str", **schema}, required)


def scenario_from_dict(data: dict, source: str = "<scenario>") -> Scenario:
    _check_tables(source, data)
    faults = [InjectedFault(**f) for f in data.get("faults", [])]
    sc = Scenario(
        name=data["name"], airframe=data.get("airframe", "paper"), plant=data.get("plant", "ideal"),
        controllers=list(data.get("controllers", ["ftc"])), estimator=data.get("estimator", "truth"),
        duration_s=float(data.get("duration_s", 60.0)), fault_time_s=data.get("fault_time_s"),
        settle_s=data.get("settle_s"), seed=int(data.get("seed", 0)), thrust_n=data.get("thrust_n"),
        reference=data.get("reference"), world=data.get("world", {}), noise=data.get("noise", {}), wind=data.get("wind", {}),
        disturbance=data.get("disturbance", {}), setpoints=data.get("setpoints", []), faults=faults,
        sim_faults=data.get("sim_faults", []), params=data.get("params", {}),
        description=data.get("description", ""), sweep=data.get("sweep", {}),
        flight=data.get("flight", {}), mission=data.get("mission", []),
        mission_plan=_beside(data["mission_plan"], source) if "mission_plan" in data else None,
    )
    _check_meaning(sc, source)
    return sc


def _beside(path: str, source: str) -> str:
    """A relative path in a scenario file is relative to that file."""
    if Path(path).is_absolute() or source == "<scenario>":
        return path
    return str(Path(source).parent / path)


def _item(seq: int, command: int, frame: int = MISSION_FRAME, params=(0.0, 0.0, 0.0, 0.0), point=None,
          alt_m: float = 0.0) -> MissionItem:
    """One MISSION_ITEM_INT; `point` a GeoPoint (None: x = y = 0, "here" or frameless)."""
    x, y = (int(round(point.lat_deg * 1e7)), int(round(point.lon_deg * 1e7))) if point else (0, 0)
    return MissionItem(seq, frame, command, 0, 1, *(float(p) for p in params), x, y, float(alt_m))


def _inline_items(entries: list[dict], home: GeoPoint, takeoff_alt_m: float | None) -> list[MissionItem]:
    """[[mission]] in the friendly form -> MissionItems; a value the vehicle would refuse names its item."""
    items, alt_m = [], takeoff_alt_m
    for i, e in enumerate(entries):
        kind, where = e["kind"], f"[[mission]] #{i + 1} ({e['kind']})"
        point = geodetic_from_ned((e.get("north_m", 0.0), e.get("east_m", 0.0), 0.0), home)
        for key in ("alt_m", "m_s"):
            if key in e and e[key] <= 0:
                raise ScenarioError(f"{where} {key}: must be positive, got {e[key]:g}")
        for key in ("hold_s", "acceptance_m"):
            if e.get(key, 0.0) < 0:
                raise ScenarioError(f"{where} {key}: must be ≥ 0, got {e[key]:g}")
        if kind in ("takeoff", "waypoint"):
            alt_m = e.get("alt_m", alt_m)
            if alt_m is None:
                raise ScenarioError(f"{where}: missing 'alt_m' (no takeoff or waypoint before it gives a height)")
        if kind == "takeoff":
            items.append(_item(i, mav.MAV_CMD_NAV_TAKEOFF, point=point, alt_m=alt_m,
                               params=(0.0, 0.0, 0.0, math.nan)))
        elif kind == "waypoint":
            yaw = e.get("yaw_deg", math.nan)
            items.append(_item(i, mav.MAV_CMD_NAV_WAYPOINT, point=point, alt_m=alt_m,
                               params=(e.get("hold_s", 0.0), e.get("acceptance_m", 0.0), 0.0, yaw)))
        elif kind == "speed":
            items.append(_item(i, mav.MAV_CMD_DO_CHANGE_SPEED, mav.MAV_FRAME_MISSION, (1.0, e["m_s"], -1.0, 0.0)))
        elif kind == "land":
            here = "north_m" not in e and "east_m" not in e
            items.append(_item(i, mav.MAV_CMD_NAV_LAND, point=None if here else point,
                               params=(0.0, 0.0, 0.0, math.nan)))
        else:
            items.append(_item(i, mav.MAV_CMD_NAV_RETURN_TO_LAUNCH, mav.MAV_FRAME_MISSION))
    return items


def _plan_file_items(path: str, home: GeoPoint) -> list[MissionItem]:
    """QGroundControl's plan file (JSON): mission.items of type SimpleItem, params [p1..p4, lat, lon, alt]
    (null = NaN)."""
    import json

    try:
        plan = json.loads(Path(path).read_text())
    except FileNotFoundError:
        raise ScenarioError(f"mission_plan: file not found: {path}") from None
    except (OSError, ValueError) as exc:
        raise ScenarioError(f"mission_plan {path}: not a plan file ({exc})") from None
    raw = plan.get("mission", {}).get("items") if isinstance(plan, dict) and isinstance(plan.get("mission"), dict) \
        else None
    if not isinstance(raw, list) or not raw:
        raise ScenarioError(f"mission_plan {path}: no mission.items")
    items = []
    for i, entry in enumerate(raw):
        where = f"mission_plan {path} item {i + 1}"
        if not isinstance(entry, dict) or entry.get("type") != "SimpleItem":
            kind = entry.get("type") if isinstance(entry, dict) else entry
            raise ScenarioError(f"{where}: type {kind!r} is not supported (only SimpleItem; "
                                "flatten surveys and patterns in QGroundControl)")
        for key in ("command", "frame"):
            if not isinstance(entry.get(key), int) or isinstance(entry.get(key), bool):
                raise ScenarioError(f"{where} {key}: expected an integer, got {entry.get(key)!r}")
        params = entry.get("params")
        if not (isinstance(params, list) and len(params) == 7
                and all(p is None or (isinstance(p, (int, float)) and not isinstance(p, bool)) for p in params)):
            raise ScenarioError(f"{where} params: expected 7 numbers or nulls, got {params!r}")
        p = [math.nan if v is None else float(v) for v in params]
        lat, lon = (0.0 if not math.isfinite(v) else v for v in p[4:6])
        auto = entry.get("autoContinue", True)
        if not isinstance(auto, bool):
            raise ScenarioError(f"{where} autoContinue: expected true or false, got {auto!r}")
        item = MissionItem(i, entry["frame"], entry["command"], 0, int(auto), *p[:4], int(round(lat * 1e7)),
                           int(round(lon * 1e7)), p[6] if math.isfinite(p[6]) else 0.0)
        if not item.is_here:
            n, e, _ = ned_from_geodetic(GeoPoint(item.lat_deg, item.lon_deg, home.alt_m), home)
            if math.hypot(n, e) > PLAN_MAX_DISTANCE_M:
                raise ScenarioError(f"{where}: {math.hypot(n, e) / 1000:.1f} km from the scenario's home "
                                    f"({home.lat_deg:.6f}, {home.lon_deg:.6f}); at most {PLAN_MAX_DISTANCE_M:g} m")
        items.append(item)
    return items


def _wrap_flight(body: list[MissionItem], flight: dict, home: GeoPoint) -> list[MissionItem]:
    """[flight]: a takeoff first, a speed change after it, a land last — each only where the mission lacks it."""
    import dataclasses

    head, tail = [], []
    if "takeoff_alt_m" in flight and not (body and body[0].command == mav.MAV_CMD_NAV_TAKEOFF):
        head.append(_item(0, mav.MAV_CMD_NAV_TAKEOFF, point=home, alt_m=flight["takeoff_alt_m"],
                          params=(0.0, 0.0, 0.0, math.nan)))
    if "cruise_speed_m_s" in flight:
        speed = _item(0, mav.MAV_CMD_DO_CHANGE_SPEED, mav.MAV_FRAME_MISSION, (1.0, flight["cruise_speed_m_s"], -1.0, 0.0))
        if not head and body and body[0].command == mav.MAV_CMD_NAV_TAKEOFF:
            head, body = [body[0]], body[1:]
        head.append(speed)
    ends = (mav.MAV_CMD_NAV_LAND, mav.MAV_CMD_NAV_RETURN_TO_LAUNCH)
    if flight.get("land") and not (body and body[-1].command in ends):
        placed = [it for it in head + body if it.command in POSITION_COMMANDS and not it.is_here]
        last = GeoPoint(placed[-1].lat_deg, placed[-1].lon_deg, home.alt_m) if placed else home
        tail.append(_item(0, mav.MAV_CMD_NAV_LAND, point=last, params=(0.0, 0.0, 0.0, math.nan)))
    return [dataclasses.replace(item, seq=i) for i, item in enumerate(head + body + tail)]


def _check_mission(sc: Scenario, source: str) -> None:
    """A flight scenario: the free plant, positive [flight] values, and a mission the vehicle accepts."""
    if not sc.has_mission:
        return
    if sc.plant != "free":
        raise ScenarioError(f"{source}: a mission needs plant = \"free\", got '{sc.plant}'")
    if sc.mission and sc.mission_plan:
        raise ScenarioError(f"{source}: give [[mission]] or mission_plan, not both")
    for key in ("takeoff_alt_m", "cruise_speed_m_s"):
        if key in sc.flight and sc.flight[key] <= 0:
            raise ScenarioError(f"{source} [flight] {key}: must be positive, got {sc.flight[key]:g}")
    try:
        items = sc.mission_items()
    except ScenarioError as exc:
        raise ScenarioError(f"{source} {exc}") from None
    if not items:
        raise ScenarioError(f"{source}: the mission is empty")
    checked = validate_mission(items)
    if not checked.ok:
        raise ScenarioError(f"{source}: the vehicle would refuse this mission: {checked.reason}")


def _check_meaning(sc: Scenario, source: str) -> None:
    """What the types cannot say: names that must exist, times inside the run, values the vehicle accepts."""
    from autopilot.control import CONTROLLERS
    from autopilot.control.profiles import ProfileError, load_profile
    from autopilot.estimator import ESTIMATORS

    for key, values in sc.sweep.items():
        if not isinstance(values, list) or not values:
            raise ScenarioError(f"{source} [sweep] {key}: expected a non-empty list")
    if sc.sweep and not any(f.kind == "servo_stuck" for f in sc.faults):
        raise ScenarioError(f"{source}: a [sweep] needs a servo_stuck entry in [[faults]] to vary")
    if sc.plant not in PLANTS:
        raise ScenarioError(f"{source}: plant must be one of {', '.join(PLANTS)}, got '{sc.plant}'")
    if sc.estimator not in ESTIMATORS:
        raise ScenarioError(f"{source}: estimator must be one of {', '.join(ESTIMATORS)}, got '{sc.estimator}'")
    for c in sc.controllers:
        if c not in CONTROLLERS:
            raise ScenarioError(f"{source}: controller '{c}' is not one of {', '.join(CONTROLLERS)}")
    if sc.reference is not None and sc.reference not in REFERENCES:
        raise ScenarioError(f"{source}: reference must be one of {', '.join(REFERENCES)}, got '{sc.reference}'")
    if sc.seed < 0:
        raise ScenarioError(f"{source}: seed must be ≥ 0, got {sc.seed}")
    if sc.duration_s <= 0:
        raise ScenarioError(f"{source}: duration_s must be positive, got {sc.duration_s:g}")
    if sc.thrust_n is not None and sc.thrust_n <= 0:
        raise ScenarioError(f"{source}: thrust_n must be positive, got {sc.thrust_n:g}")
    try:
        profile = load_profile(_airframe_path(sc.airframe, source))
    except ProfileError as exc:
        raise ScenarioError(f"{source}: airframe: {exc}") from None
    end = sc.duration_s
    if sc.fault_time_s is not None and not 0 < sc.fault_time_s < end:
        raise ScenarioError(f"{source}: fault_time_s = {sc.fault_time_s:g} s is not inside the run (0..{end:g} s)")
    if sc.settle_s is not None and not 0 <= sc.settle_s < (sc.fault_time_s or end):
        raise ScenarioError(f"{source}: settle_s = {sc.settle_s:g} s must be ≥ 0 and before the fault")
    for i, f in enumerate(sc.faults):
        where = f"{source} [[faults]] #{i + 1}"
        if f.kind not in INJECTED_KINDS:
            raise ScenarioError(f"{where}: kind '{f.kind}' is not one of {', '.join(INJECTED_KINDS)}")
        if not 0 <= f.t_s < end:
            raise ScenarioError(f"{where}: t_s = {f.t_s:g} s is after the end of the run ({end:g} s)"
                                if f.t_s >= end else f"{where}: t_s must be ≥ 0, got {f.t_s:g}")
        if f.kind != "clear":
            _build(where, lambda: f.to_fault().check_servo_range(profile.airframe.tilt_max_deg))
    for angle in sc.sweep.get("stuck_angle_deg", []):
        _build(f"{source} [sweep] stuck_angle_deg", lambda: check_servo_angle(angle, profile.airframe.tilt_max_deg))
    for i, f in enumerate(sc.sim_faults):
        _build(f"{source} [[sim_faults]] #{i + 1}",
               lambda: Fault(**f).check_servo_range(profile.airframe.tilt_max_deg))
    _build(source, sc.world_config)
    _build(f"{source} [disturbance]", sc.make_disturbance)
    _check_params(sc, profile, source)
    _check_mission(sc, source)


def _build(where: str, make):
    try:
        return make()
    except (TypeError, ValueError) as exc:
        raise ScenarioError(f"{where}: {exc}") from None


def _check_params(sc: Scenario, profile, source: str) -> None:
    """[params] through the same checks a PARAM_SET meets: the autopilot's registry and the sim's own list."""
    from autopilot.flight_stack import FlightStack
    from autopilot.params import ParamError, Settings

    from .link import sim_parameters
    from .world import World

    registry = FlightStack(profile, Settings(hover_thrust_n=profile.airframe.hover_thrust_n)).make_registry()
    sim_params = sim_parameters(World(profile.airframe, sc.world_config()))
    for name, value in sc.params.items():
        where = f"{source} [params] {name}"
        _check_value(where, value, "float")
        if name in sim_params:
            reason = sim_params[name].refusal(float(value))
            if reason:
                raise ScenarioError(f"{where}: {reason}")
            continue
        try:
            registry.set(name, float(value))
        except ParamError as exc:
            known = ", ".join(sorted([*registry.params, *sim_params]))
            hint = f" (known: {known})" if name not in registry.params else ""
            raise ScenarioError(f"{where}: {exc}{hint}") from None


def _airframe_path(airframe: str, source: str) -> str:
    """An airframe given as a relative .toml path is relative to the scenario file."""
    if airframe.endswith(".toml") and not Path(airframe).is_absolute() and source not in ("<scenario>",):
        candidate = Path(source).parent / airframe
        if candidate.is_file():
            return str(candidate)
    return airframe


CAMPAIGN_PREFIX = "campaign_"  # scenarios/campaign_*.toml are campaign files (gcs_tools.campaign), not scenarios


def shipped_scenarios() -> list[str]:
    from importlib import resources

    return sorted(p.name[:-5] for p in resources.files("tri_ftc_scenarios").iterdir()
                  if p.name.endswith(".toml") and not p.name.startswith(CAMPAIGN_PREFIX))


def shipped_or_given(path: str | Path) -> Path:
    """`path`, or, when it is a bare name with no such file, the shipped file of that name (every install
    has `scenarios/*.toml` as the package tri_ftc_scenarios)."""
    path = Path(path)
    if _bare_name(path):
        from importlib import resources

        shipped = resources.files("tri_ftc_scenarios").joinpath(f"{path.name}.toml")
        if shipped.is_file():
            return Path(str(shipped))
    return path


def _bare_name(path: Path) -> bool:
    """A name like `paper_table1`: no such file, no .toml suffix, no folder."""
    return not path.is_file() and path.suffix != ".toml" and len(path.parts) == 1


def read_toml(path: Path, error: type[ValueError], what: str) -> dict:
    """A TOML file's table; a missing file or a syntax error is `error`, with the path."""
    if not path.is_file():
        raise error(f"{what} file not found: {path}")
    try:
        return tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise error(f"{path}: {exc}") from None


def load_scenario(path: str | Path) -> Scenario:
    """A scenario file, or the name of a shipped one (`paper_table1`), which every install has."""
    given = Path(path)
    path = shipped_or_given(given)
    if path == given and _bare_name(given):  # a name, and nothing shipped by it
        raise ScenarioError(f"no scenario file '{given}' and no shipped scenario of that name "
                            f"(shipped: {', '.join(shipped_scenarios())})")
    sc = scenario_from_dict(read_toml(path, ScenarioError, "scenario"), str(path))
    sc.path = path
    return sc
