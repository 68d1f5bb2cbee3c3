"""Campaign files (TOML): which runs a campaign is made of. Pure: no processes, no files written.

```toml
name = "campaign_small"
description = "what is asked"
seed = 1                       # every case's draws and noise seed come from this and the case's index
case_timeout_s = 300.0         # wall seconds a case may take before it is recorded as timed out
equivalence = 0.01             # fraction of cases re-run over UDP between processes (0: none); at
                               # least one per controller whenever it is > 0

[success]                      # what "survived" means (defaults shown)
attitude_deg = 5.0             # attitude experiments: no axis beyond this after settling (the report's "held")
horizontal_m = 3.0             # flights: landed and disarmed, after-fault horizontal error within this,
landing_m = 2.0                # landing point within this,
touchdown_m_s = 1.0            # touchdown no faster than this

[report]
heatmap = ["stuck_angle_deg", "wind_m_s"]   # the success map's x and y (default: the first two axes varied)

[[groups]]                     # a campaign's cases are the union of its groups (or one group at top level)
name = "ideal"
scenario = "paper_table1"      # base scenario: a shipped name or a path relative to this file
controllers = ["ftc", "smc"]   # default: the scenario's own; every case is flown by each of them
[groups.grid]                  # every combination (lists, or {from, to, step})
stuck_angle_deg = {from = -30.0, to = 30.0, step = 2.5}
fault_time_s = [20.0, 30.0]
[groups.random]                # `samples` seeded draws at every grid point
samples = 2
inertia_scale = {uniform = [0.8, 1.2]}
```

Axes (grid or random): `scenario` (set-point schedule or mission), `duration_s`, `seed` (noise; default
drawn), `fault_kind` (servo_stuck | servo_drift | servo_oscillation | motor_loss | motor_off | none),
`fault_time_s`, `stuck_angle_deg` (the stuck, drift-start or oscillation-centre angle), `drift_rate_deg_s`,
`oscillation_amplitude_deg`, `oscillation_freq_hz`, `motor`, `motor_loss_factor`, `wind_m_s`,
`wind_dir_deg` (towards, from north; default 90), `gust_std_m_s`, `mass_scale`, `inertia_scale` (all
three axes), and `params.NAME` for any autopilot parameter. Random draws: `{uniform = [lo, hi]}`,
`{normal = [mean, std]}`, `{integers = [lo, hi]}` (inclusive), `{choice = [...]}`.

A case has one fault: the base scenario's first, changed by the axes; an axis that does not apply to
its kind (a stuck angle for a motor fault) is ignored there, and the table's columns show what the case
is. `params.SIM_*` is refused: in-process runs take the world from the axes, not from sim parameters. Each case becomes a scenario through
`sim.scenario.scenario_from_dict`, so it meets every check a scenario file meets, before anything runs.
"""
from __future__ import annotations

import copy
import hashlib
import json
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from sim.scenario import Scenario, ScenarioError, load_scenario, read_toml, scenario_from_dict, shipped_or_given


class CampaignError(ValueError):
    pass


FAULT_KINDS = ("servo_stuck", "servo_drift", "servo_oscillation", "motor_loss", "motor_off", "none")
_FLOAT_AXES = ("duration_s", "fault_time_s", "stuck_angle_deg", "drift_rate_deg_s", "oscillation_amplitude_deg",
               "oscillation_freq_hz", "motor_loss_factor", "wind_m_s", "wind_dir_deg", "gust_std_m_s", "mass_scale",
               "inertia_scale")
_INT_AXES = ("seed", "motor")
_STR_AXES = ("scenario", "fault_kind")
AXES = _STR_AXES + _FLOAT_AXES + _INT_AXES
PARAM_PREFIX = "params."
_FREE_ONLY = ("wind_m_s", "wind_dir_deg", "gust_std_m_s", "mass_scale")  # only the free plant has air and weight
_TOP = {"name", "description", "seed", "case_timeout_s", "equivalence", "success", "report", "groups",
        "scenario", "controllers", "grid", "random"}
_GROUP = {"name", "scenario", "controllers", "grid", "random"}
_DRAWS = ("uniform", "normal", "integers", "choice")


@dataclass(frozen=True)
class Success:
    attitude_deg: float = 5.0
    horizontal_m: float = 3.0
    landing_m: float = 2.0
    touchdown_m_s: float = 1.0


@dataclass
class Case:
    """One run: a scenario (its TOML table, checked), one controller, and the axis values that made it."""

    index: int
    group: str
    controller: str
    values: dict  # the axes as drawn or listed (what the table's input columns show)
    data: dict  # the scenario's table, ready for scenario_from_dict
    source: str  # the base scenario's path (relative paths inside it resolve against it)

    def scenario(self) -> Scenario:
        sc = scenario_from_dict(copy.deepcopy(self.data), self.source)
        sc.path = Path(self.source)
        return sc


@dataclass
class Campaign:
    name: str
    path: Path
    seed: int
    cases: list[Case]
    description: str = ""
    case_timeout_s: float = 300.0
    equivalence: float = 0.01
    success: Success = field(default_factory=Success)
    heatmap: tuple[str, str] | None = None
    axes: list[str] = field(default_factory=list)  # every axis some group varies, in file order
    drawn_axes: list[str] = field(default_factory=list)  # those drawn in [random] (the report bins them)
    digest: str = ""  # of the file's meaning: a resumed campaign must be the same campaign

    @property
    def controllers(self) -> list[str]:
        return sorted({c.controller for c in self.cases})

    def equivalence_sample(self) -> list[int]:
        """Case indices re-run over UDP: a seeded `equivalence` fraction, topped up to one per controller."""
        if self.equivalence <= 0 or not self.cases:
            return []
        rng = np.random.default_rng([self.seed, 0xE0])
        count = min(len(self.cases), max(1, math.ceil(self.equivalence * len(self.cases))))
        chosen = set(int(i) for i in rng.choice(len(self.cases), size=count, replace=False))
        for controller in self.controllers:
            if not any(self.cases[i].controller == controller for i in chosen):
                mine = [c.index for c in self.cases if c.controller == controller]
                chosen.add(int(mine[int(rng.integers(len(mine)))]))
        return sorted(chosen)


def case_seed(campaign_seed: int, *draw: int) -> int:
    """A noise seed from the campaign seed and a draw's index: the same for every controller of a draw
    (a paired comparison), independent of the order the cases run in."""
    return int(np.random.SeedSequence([campaign_seed, *draw]).generate_state(1)[0] & 0x7FFFFFFF)


def load_campaign(path: str | Path) -> Campaign:
    """A campaign file, or the name of a shipped one; every case is built and checked here."""
    path = shipped_or_given(path)
    data = read_toml(path, CampaignError, "campaign")
    return campaign_from_dict(data, path)


def campaign_from_dict(data: dict, path: Path) -> Campaign:
    src = str(path)
    _keys(src, data, _TOP)
    if "groups" in data and any(k in data for k in ("scenario", "controllers", "grid", "random")):
        raise CampaignError(f"{src}: give either [[groups]] or a top-level scenario/grid/random, not both")
    name = _typed(src, "name", data.get("name", path.stem), str)
    seed = _typed(src, "seed", data.get("seed", 0), int)
    if seed < 0:
        raise CampaignError(f"{src}: seed must be ≥ 0, got {seed}")
    timeout = float(_typed(src, "case_timeout_s", data.get("case_timeout_s", 300.0), (int, float)))
    if not (math.isfinite(timeout) and timeout > 0):
        raise CampaignError(f"{src}: case_timeout_s must be positive, got {timeout:g}")
    equivalence = float(_typed(src, "equivalence", data.get("equivalence", 0.01), (int, float)))
    if not 0.0 <= equivalence <= 1.0:
        raise CampaignError(f"{src}: equivalence must be a fraction in 0..1, got {equivalence:g}")
    success = _success(src, data.get("success", {}))
    groups = data.get("groups", [{k: data[k] for k in ("scenario", "controllers", "grid", "random") if k in data}])
    if not isinstance(groups, list) or not groups:
        raise CampaignError(f"{src}: [[groups]] must be a non-empty list of tables")
    cases, axes, drawn = [], [], []
    for g, group in enumerate(groups):
        cases += _group_cases(src, path.parent, g, group, seed, len(cases), axes, drawn)
    if not cases:
        raise CampaignError(f"{src}: the campaign has no cases")
    report = data.get("report", {})
    _keys(f"{src} [report]", report, {"heatmap"})
    heatmap = report.get("heatmap")
    if heatmap is not None:
        if not (isinstance(heatmap, list) and len(heatmap) == 2 and all(isinstance(a, str) for a in heatmap)):
            raise CampaignError(f"{src} [report] heatmap: expected two axis names, got {heatmap!r}")
        numeric = [a for a in axes if a not in _STR_AXES]
        for a in heatmap:
            if a not in numeric:
                raise CampaignError(f"{src} [report] heatmap: '{a}' is not a numeric axis this campaign varies "
                                    f"({', '.join(numeric) or 'none'})")
        heatmap = tuple(heatmap)
    digest = hashlib.sha256(json.dumps([data, [(c.data, c.source) for c in cases]], sort_keys=True,
                                       default=str).encode()).hexdigest()[:16]
    description = _typed(src, "description", data.get("description", ""), str)
    return Campaign(name, path, seed, cases, description, timeout, equivalence, success, heatmap, axes,
                    [a for a in axes if a in drawn], digest)


def _keys(where: str, table, allowed: set[str]) -> None:
    if not isinstance(table, dict):
        raise CampaignError(f"{where}: expected a table, got {table!r}")
    for key in table:
        if key not in allowed:
            raise CampaignError(f"{where}: unknown key '{key}' (known: {', '.join(sorted(allowed))})")


def _typed(where: str, key: str, value, kinds):
    if isinstance(value, bool) or not isinstance(value, kinds):
        raise CampaignError(f"{where}: {key} has the wrong type ({type(value).__name__}: {value!r})")
    return value


def _success(src: str, table) -> Success:
    _keys(f"{src} [success]", table, set(Success.__dataclass_fields__))
    for key, value in table.items():
        _typed(f"{src} [success]", key, value, (int, float))
        if not (math.isfinite(value) and value > 0):
            raise CampaignError(f"{src} [success] {key}: must be positive, got {value:g}")
    return Success(**{k: float(v) for k, v in table.items()})


def _axis_name(where: str, key: str) -> str:
    if key.startswith(PARAM_PREFIX + "SIM_"):
        raise CampaignError(f"{where}: {key}: simulator parameters are not applied in-process (vary the world "
                            "with the axes: wind_m_s, mass_scale, inertia_scale, fault_kind, …)")
    if key in AXES or (key.startswith(PARAM_PREFIX) and len(key) > len(PARAM_PREFIX)):
        return key
    raise CampaignError(f"{where}: unknown axis '{key}' (known: {', '.join(AXES)}, params.NAME)")


def _check_axis_value(where: str, key: str, value):
    """The type an axis takes (the scenario checks the ranges, with the vehicle's own limits)."""
    if key in _STR_AXES:
        if not isinstance(value, str):
            raise CampaignError(f"{where} {key}: expected a string, got {value!r}")
        if key == "fault_kind" and value not in FAULT_KINDS:
            raise CampaignError(f"{where} fault_kind: '{value}' is not one of {', '.join(FAULT_KINDS)}")
        return value
    if key in _INT_AXES:
        if isinstance(value, bool) or not isinstance(value, int):
            raise CampaignError(f"{where} {key}: expected an integer, got {value!r}")
        return value
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise CampaignError(f"{where} {key}: expected a finite number, got {value!r}")
    return float(value)


def _grid_values(where: str, key: str, spec) -> list:
    if isinstance(spec, dict):
        _keys(f"{where} {key}", spec, {"from", "to", "step"})
        missing = [k for k in ("from", "to", "step") if k not in spec]
        if missing:
            raise CampaignError(f"{where} {key}: a range needs from, to and step (missing {', '.join(missing)})")
        kinds = int if key in _INT_AXES else (int, float)
        lo, hi, step = (float(_typed(f"{where} {key}", k, spec[k], kinds)) for k in ("from", "to", "step"))
        if not (math.isfinite(lo) and math.isfinite(hi) and step > 0 and hi >= lo):
            raise CampaignError(f"{where} {key}: need from ≤ to and step > 0, got {lo:g}, {hi:g}, {step:g}")
        count = int(math.floor((hi - lo) / step + 1e-9)) + 1
        values = [round(lo + i * step, 9) for i in range(count)]
        if key in _INT_AXES:
            values = [int(v) for v in values]
    elif isinstance(spec, list) and spec:
        values = spec
    else:
        raise CampaignError(f"{where} {key}: expected a non-empty list or {{from, to, step}}, got {spec!r}")
    return [_check_axis_value(where, key, v) for v in values]


def _draw_spec(where: str, key: str, spec) -> tuple[str, list]:
    if not (isinstance(spec, dict) and len(spec) == 1 and next(iter(spec)) in _DRAWS):
        raise CampaignError(f"{where} {key}: expected one of {{uniform = [lo, hi]}}, {{normal = [mean, std]}}, "
                            f"{{integers = [lo, hi]}}, {{choice = [...]}}; got {spec!r}")
    kind, args = next(iter(spec.items()))
    if not isinstance(args, list) or not args:
        raise CampaignError(f"{where} {key}: {kind} needs a list, got {args!r}")
    if kind == "choice":
        return kind, [_check_axis_value(where, key, v) for v in args]
    if len(args) != 2 or not all(isinstance(a, (int, float)) and not isinstance(a, bool) and math.isfinite(a)
                                 for a in args):
        raise CampaignError(f"{where} {key}: {kind} needs two finite numbers, got {args!r}")
    if kind == "integers" and not all(isinstance(a, int) for a in args):
        raise CampaignError(f"{where} {key}: integers needs two integers, got {args!r}")
    if kind in ("uniform", "integers") and args[1] < args[0]:
        raise CampaignError(f"{where} {key}: {kind} needs lo ≤ hi, got {args!r}")
    if kind == "normal" and args[1] < 0:
        raise CampaignError(f"{where} {key}: normal needs std ≥ 0, got {args!r}")
    if (kind == "integers") != (key in _INT_AXES) or key in _STR_AXES:
        raise CampaignError(f"{where} {key}: {kind} does not draw this axis's type "
                            f"({'integers or choice' if key in _INT_AXES else 'choice' if key in _STR_AXES else 'uniform, normal or choice'})")
    return kind, args


def _draw(rng: np.random.Generator, kind: str, args: list):
    if kind == "uniform":
        return round(float(rng.uniform(args[0], args[1])), 6)
    if kind == "normal":
        return round(float(rng.normal(args[0], args[1])), 6)
    if kind == "integers":
        return int(rng.integers(args[0], args[1], endpoint=True))
    return args[int(rng.integers(len(args)))]


def _group_cases(src: str, folder: Path, g: int, group: dict, seed: int, first_index: int, axes: list,
                 drawn: list) -> list[Case]:
    where = f"{src} group {g + 1}"
    _keys(where, group, _GROUP)
    gname = _typed(where, "name", group.get("name", f"group{g + 1}"), str)
    where = f"{src} group '{gname}'"
    grid_table, random_table = group.get("grid", {}), group.get("random", {})
    for table_name, table in (("grid", grid_table), ("random", random_table)):
        if not isinstance(table, dict):
            raise CampaignError(f"{where} [{table_name}]: expected a table, got {table!r}")
    grid = {_axis_name(f"{where} [grid]", k): _grid_values(f"{where} [grid]", k, v) for k, v in grid_table.items()}
    random_table = dict(random_table)
    samples = random_table.pop("samples", 1)
    if isinstance(samples, bool) or not isinstance(samples, int) or samples < 1:
        raise CampaignError(f"{where} [random] samples: expected a positive integer, got {samples!r}")
    draws = {_axis_name(f"{where} [random]", k): _draw_spec(f"{where} [random]", k, v) for k, v in random_table.items()}
    both = set(grid) & set(draws)
    if both:
        raise CampaignError(f"{where}: {', '.join(sorted(both))} is in both [grid] and [random]")
    for a in [*grid, *draws]:
        if a not in axes:
            axes.append(a)
    drawn += [a for a in draws if a not in drawn]
    if "scenario" not in group and "scenario" not in grid and "scenario" not in draws:
        raise CampaignError(f"{where}: needs a base scenario (scenario = \"NAME\" or a path)")
    bases: dict[str, tuple[dict, str, Scenario]] = {}

    def base(ref: str):
        if ref not in bases:
            bases[ref] = _base_scenario(where, folder, ref)
        return bases[ref]

    controllers = group.get("controllers")
    if controllers is not None and not (isinstance(controllers, list) and controllers
                                        and all(isinstance(c, str) for c in controllers)):
        raise CampaignError(f"{where}: controllers must be a non-empty list of names, got {controllers!r}")
    points = [{}]
    for key, values in grid.items():
        points = [{**p, key: v} for p in points for v in values]
    cases = []
    for p, point in enumerate(points):
        for s in range(samples):
            rng = np.random.default_rng([seed, g, p, s])
            values = {**point, **{k: _draw(rng, *spec) for k, spec in draws.items()}}
            ref = values.get("scenario", group.get("scenario"))
            data, source, base_sc = base(_check_axis_value(where, "scenario", ref))
            for controller in controllers or base_sc.controllers:
                index = first_index + len(cases)
                case_values = {"seed": case_seed(seed, g, p, s), **values}
                label = ", ".join(f"{k} = {v}" for k, v in values.items()) or "the base scenario"
                try:
                    table = apply_case(data, case_values, base_sc.plant)
                    table["controllers"] = [controller]
                    table["name"] = f"{base_sc.name}#{index}"
                    scenario_from_dict(copy.deepcopy(table), source)
                except (ScenarioError, CampaignError) as exc:
                    raise CampaignError(f"{where}, case {index} ({label}, {controller}): {exc}") from None
                cases.append(Case(index, gname, controller, case_values, table, source))
    return cases


def _base_scenario(where: str, folder: Path, ref: str) -> tuple[dict, str, Scenario]:
    path = Path(ref)
    candidate = path if path.is_absolute() else folder / path
    try:
        sc = load_scenario(candidate if candidate.is_file() else ref)
    except ScenarioError as exc:
        raise CampaignError(f"{where} scenario: {exc}") from None
    if sc.sweep:
        raise CampaignError(f"{where} scenario: {sc.path} has a [sweep]; a campaign varies its own axes")
    data = tomllib.loads(Path(sc.path).read_text())
    return data, str(Path(sc.path).resolve()), sc


def apply_case(base: dict, values: dict, plant: str) -> dict:
    """The base scenario's table with a case's axis values written into it (a new table)."""
    data = copy.deepcopy(base)
    data.pop("description", None)
    for key in values:
        if key in _FREE_ONLY and plant != "free":
            raise CampaignError(f"{key}: the {plant} plant has no {'air' if key != 'mass_scale' else 'weight to carry'}"
                                " (only plant = \"free\")")
    if "duration_s" in values:
        data["duration_s"] = values["duration_s"]
    if "seed" in values:
        data["seed"] = values["seed"]
    _apply_fault(data, values)
    world = data.setdefault("world", {})
    if "mass_scale" in values:
        world["mass_scale"] = values["mass_scale"]
    if "inertia_scale" in values:
        world["inertia_scale"] = [values["inertia_scale"]] * 3
    if any(k in values for k in ("wind_m_s", "wind_dir_deg", "gust_std_m_s")):
        wind = data.setdefault("wind", {})
        mean = wind.get("mean_ned_m_s", [0.0, 0.0, 0.0])
        speed = values.get("wind_m_s", math.hypot(mean[0], mean[1]))
        towards = math.radians(values.get("wind_dir_deg", math.degrees(math.atan2(mean[1], mean[0]))
                                          if math.hypot(mean[0], mean[1]) > 0 else 90.0))
        wind["mean_ned_m_s"] = [round(speed * math.cos(towards), 9), round(speed * math.sin(towards), 9),
                                mean[2]]
        if "gust_std_m_s" in values:
            wind["gust_std_m_s"] = values["gust_std_m_s"]
    params = {k[len(PARAM_PREFIX):]: v for k, v in values.items() if k.startswith(PARAM_PREFIX)}
    if params:
        data["params"] = {**data.get("params", {}), **params}
    return data


def _apply_fault(data: dict, values: dict) -> None:
    """The case's one fault: the base's first (injected or scheduled), changed by the fault axes."""
    fault_axes = ("fault_kind", "fault_time_s", "stuck_angle_deg", "drift_rate_deg_s", "oscillation_amplitude_deg",
                  "oscillation_freq_hz", "motor", "motor_loss_factor")
    if not any(k in values for k in fault_axes):
        return
    injected = [f for f in data.get("faults", []) if f.get("kind") != "clear"]
    scheduled = data.get("sim_faults", [])
    first = dict(injected[0]) if injected else ({"kind": scheduled[0]["kind"], "t_s": scheduled[0].get("start_s"),
                                                 **scheduled[0]} if scheduled else {})
    kind = values.get("fault_kind", first.get("kind"))
    if kind is None:
        raise CampaignError("the base scenario has no fault to vary: give fault_kind")
    data.pop("faults", None)
    data.pop("sim_faults", None)
    if kind == "none":
        data.pop("fault_time_s", None)
        return
    t_s = values.get("fault_time_s", first.get("t_s", data.get("fault_time_s")))
    if t_s is None:
        raise CampaignError(f"fault_kind = {kind}: the base scenario has no fault time: give fault_time_s")
    angle = values.get("stuck_angle_deg", first.get("angle_deg"))
    if kind in ("servo_stuck", "motor_loss", "motor_off"):
        fault = {"t_s": t_s, "kind": kind}
        if kind == "servo_stuck" and angle is not None:
            fault["angle_deg"] = angle
        if kind != "servo_stuck":
            fault["instance"] = values.get("motor", first.get("instance", 1) if first.get("kind", "").startswith(
                "motor") else 1)
        if kind == "motor_loss":
            fault["factor"] = values.get("motor_loss_factor", first.get("factor", 0.5))
        data["faults"] = [fault]
    else:
        fault = {"kind": kind, "start_s": t_s}
        if angle is not None:
            fault["angle_deg"] = angle
        if kind == "servo_drift":
            fault["rate_deg_s"] = values.get("drift_rate_deg_s", first.get("rate_deg_s", 0.5))
        else:
            fault["amplitude_deg"] = values.get("oscillation_amplitude_deg", first.get("amplitude_deg", 2.0))
            fault["freq_hz"] = values.get("oscillation_freq_hz", first.get("freq_hz", 1.0))
        data["sim_faults"] = [fault]
    data["fault_time_s"] = t_s
