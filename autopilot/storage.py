"""Persistent parameters and missions, so nothing is lost on a restart.

Two JSON files in one directory, each tagged with a format name and version:

    params.json    {"format": "tri-ftc-params", "version": 1, "params": {"FTC_C1_R": 1.5, ...}}
    missions.json  {"format": "tri-ftc-missions", "version": 1,
                    "missions": {"0": [{"seq": 0, "frame": 6, ..., "z": 10.0}, ...], "1": [...], "2": [...]}}

Only parameters that differ from the profile defaults are stored, so a changed profile still takes effect
for everything the user never touched. Mission floats that are not finite (a NaN yaw means "unchanged")
are written as the strings "nan", "inf", "-inf" so the files stay strict JSON.

A write goes to a temp file in the same directory, is fsynced, renamed over the old file and the directory
is fsynced: a kill -9 or power cut leaves the old file or the new one, never a mix. Reading never raises on
bad content: whatever cannot be used is skipped and described in `Storage.warnings` (sent as STATUSTEXT).
"""
from __future__ import annotations

import contextlib
import json
import math
import os
import tempfile
import typing
from collections.abc import Mapping
from dataclasses import asdict, fields
from pathlib import Path
from typing import Any

from .flight.geofence import MissionStore
from .flight.mission import MissionItem
from .geo import GeoPoint
from .params import ParamError, ParamRegistry

PARAMS_FILE = "params.json"
MISSIONS_FILE = "missions.json"
PARAMS_FORMAT = "tri-ftc-params"
MISSIONS_FORMAT = "tri-ftc-missions"
FORMAT_VERSION = 1

MISSION_TYPE_NAMES = {0: "mission", 1: "fence", 2: "rally"}
RESTORE_ORDER = (1, 2, 0)  # fence first: a mission is checked against the fence on upload

# MAV_CMD_PREFLIGHT_STORAGE param1, see `preflight_storage`
PARAM_READ, PARAM_WRITE, PARAM_RESET = 0, 1, 2

_ITEM_TYPES = typing.get_type_hints(MissionItem)
_ITEM_FIELDS = tuple(f.name for f in fields(MissionItem))
_NON_FINITE = {"nan": math.nan, "inf": math.inf, "-inf": -math.inf}


def default_storage_dir(environ: Mapping[str, str] | None = None) -> Path:
    """Per user, following the XDG base directory spec (state = data that should survive a restart):
    `$TRI_FTC_STORAGE` if set, else `$XDG_STATE_HOME/tri-ftc` (if absolute), else `~/.local/state/tri-ftc`."""
    env = os.environ if environ is None else environ
    if env.get("TRI_FTC_STORAGE"):
        return Path(env["TRI_FTC_STORAGE"]).expanduser()
    state = env.get("XDG_STATE_HOME")
    if state and Path(state).is_absolute():
        return Path(state) / "tri-ftc"
    return Path.home() / ".local" / "state" / "tri-ftc"


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _finite_float(value: Any) -> float | None:
    """`value` as a float if it is a finite number (JSON's true/false are not), else None."""
    if not _is_number(value):
        return None
    try:
        number = float(value)
    except OverflowError:
        return None
    return number if math.isfinite(number) else None


def _fsync_dir(directory: Path) -> None:
    """Makes the rename itself durable; without it a power cut may bring back the old directory entry."""
    fd = os.open(directory, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def write_atomic(path: Path, text: str) -> None:
    """Replace `path` with `text` so that any crash leaves either the old or the new content."""
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
    _fsync_dir(path.parent)


def _encode_float(value: float) -> float | str:
    return value if math.isfinite(value) else repr(value)  # "nan", "inf", "-inf"


def _decode_field(name: str, value: Any) -> Any:
    """One MissionItem field from JSON; ValueError says what is wrong."""
    if _ITEM_TYPES[name] is int:
        if isinstance(value, int) and not isinstance(value, bool):
            return value
        raise ValueError(f"{name} = {value!r} is not an integer")
    if _is_number(value):
        return float(value)
    if isinstance(value, str) and value.lower() in _NON_FINITE:
        return _NON_FINITE[value.lower()]
    raise ValueError(f"{name} = {value!r} is not a number")


def _decode_item(raw: Any) -> MissionItem:
    if not isinstance(raw, dict):
        raise TypeError(f"{raw!r} is not an object")
    missing = [name for name in _ITEM_FIELDS if name not in raw]
    unknown = [name for name in raw if name not in _ITEM_FIELDS]
    if missing or unknown:
        raise ValueError(f"missing fields {missing}, unknown fields {unknown}")
    return MissionItem(**{name: _decode_field(name, raw[name]) for name in _ITEM_FIELDS})


class Storage:
    """The two files in `directory`, owned by one process (opening removes temp files left by a killed
    writer). Loads append to `warnings`; saves that fail (disk full, read-only) append to `warnings` and
    return False rather than raise, so flying never stops for a disk."""

    def __init__(self, directory: Path | str):
        self.directory = Path(directory)
        self.directory.mkdir(parents=True, exist_ok=True)
        self.warnings: list[str] = []
        self._remove_stale_temp_files()

    @property
    def params_path(self) -> Path:
        return self.directory / PARAMS_FILE

    @property
    def missions_path(self) -> Path:
        return self.directory / MISSIONS_FILE

    def take_warnings(self) -> list[str]:
        """The warnings so far, emptying the list (for sending each once)."""
        taken, self.warnings = self.warnings, []
        return taken

    def _remove_stale_temp_files(self) -> None:
        """Temp files a killed writer left behind; the real files are untouched by a kill."""
        for name in (PARAMS_FILE, MISSIONS_FILE):
            for stale in self.directory.glob(f".{name}.*.tmp"):
                with contextlib.suppress(OSError):
                    stale.unlink()

    # --- files -------------------------------------------------------------------------------
    def _save(self, path: Path, fmt: str, key: str, payload: Any) -> bool:
        text = json.dumps({"format": fmt, "version": FORMAT_VERSION, key: payload}, indent=1, allow_nan=False)
        try:
            write_atomic(path, text + "\n")
        except OSError as exc:
            self.warnings.append(f"{path.name} not saved: {exc.strerror or exc}")
            return False
        return True

    def _load(self, path: Path, fmt: str, key: str) -> Any:
        """The payload under `key`, or None (with a warning unless the file simply does not exist yet)."""
        try:
            text = path.read_bytes().decode("utf-8")
        except FileNotFoundError:
            return None
        except (OSError, UnicodeDecodeError) as exc:
            self.warnings.append(f"{path.name} unreadable, ignored: {exc}")
            return None
        try:
            doc = json.loads(text)
        except (json.JSONDecodeError, RecursionError) as exc:
            self.warnings.append(f"{path.name} is not valid JSON ({exc}), ignored")
            return None
        if not isinstance(doc, dict) or doc.get("format") != fmt:
            self.warnings.append(f"{path.name} is not a {fmt} file, ignored")
            return None
        if doc.get("version") != FORMAT_VERSION:
            self.warnings.append(f"{path.name} has version {doc.get('version')!r}, "
                                 f"expected {FORMAT_VERSION}, ignored")
            return None
        if key not in doc:
            self.warnings.append(f"{path.name} has no '{key}', ignored")
            return None
        return doc[key]

    # --- parameters --------------------------------------------------------------------------
    def save_params(self, values: Mapping[str, float]) -> bool:
        """Replace the stored parameters with `values`; non-finite values are dropped with a warning."""
        finite = {}
        for name, value in values.items():
            number = _finite_float(value)
            if number is None:
                self.warnings.append(f"{name} = {value!r} is not a finite number, not saved")
            else:
                finite[name] = number
        return self._save(self.params_path, PARAMS_FORMAT, "params", finite)

    def load_params(self) -> dict[str, float]:
        raw = self._load(self.params_path, PARAMS_FORMAT, "params")
        if raw is None:
            return {}
        if not isinstance(raw, dict):
            self.warnings.append(f"{PARAMS_FILE}: 'params' is not an object, ignored")
            return {}
        values = {}
        for name, value in raw.items():
            number = _finite_float(value)
            if number is None:
                self.warnings.append(f"{PARAMS_FILE}: {name} = {value!r} is not a finite number, dropped")
            else:
                values[name] = number
        return values

    # --- missions ----------------------------------------------------------------------------
    def save_missions(self, items: Mapping[int, list[MissionItem]]) -> bool:
        """Replace the stored missions (all types) with `items`, e.g. `MissionStore.items`."""
        payload = {str(mission_type): [{k: _encode_float(v) if isinstance(v, float) else v
                                        for k, v in asdict(item).items()} for item in item_list]
                   for mission_type, item_list in items.items()}
        return self._save(self.missions_path, MISSIONS_FORMAT, "missions", payload)

    def load_missions(self) -> dict[int, list[MissionItem]]:
        """Every mission type whose list decodes completely; a list with one bad item is dropped whole,
        since flying part of a mission is worse than flying none."""
        raw = self._load(self.missions_path, MISSIONS_FORMAT, "missions")
        if raw is None:
            return {}
        if not isinstance(raw, dict):
            self.warnings.append(f"{MISSIONS_FILE}: 'missions' is not an object, ignored")
            return {}
        missions = {}
        for key, raw_items in raw.items():
            try:
                mission_type = int(key)
            except ValueError:
                self.warnings.append(f"{MISSIONS_FILE}: mission type {key!r} is not a number, dropped")
                continue
            name = MISSION_TYPE_NAMES.get(mission_type, f"type {mission_type}")
            if not isinstance(raw_items, list):
                self.warnings.append(f"{MISSIONS_FILE}: {name} is not a list, dropped")
                continue
            try:
                missions[mission_type] = [_decode_item(raw_item) for raw_item in raw_items]
            except (ValueError, TypeError, OverflowError) as exc:
                self.warnings.append(f"{MISSIONS_FILE}: {name} dropped, bad item: {exc}")
        return missions


# --- applying what was loaded -------------------------------------------------------------------
def param_values(registry: ParamRegistry) -> dict[str, float]:
    """The registry's own parameters (not the simulator's SIM_ ones); at start-up these are the defaults."""
    return {name: registry.get(name) for name in registry.params}


def changed_params(registry: ParamRegistry, defaults: Mapping[str, float]) -> dict[str, float]:
    """What needs storing: the parameters whose value differs from the snapshot `defaults`."""
    return {name: value for name, value in param_values(registry).items() if defaults.get(name) != value}


def apply_params(registry: ParamRegistry, values: Mapping[str, float]) -> list[str]:
    """Set each value through `registry.set`, so stored values pass the same checks as a PARAM_SET.
    Refused ones are retried while others succeed (a cross-check such as TILT_LO < TILT_HI may depend on
    the order); what stays refused keeps its current value and is returned as warnings."""
    pending, refused = dict(values), {}
    while pending:
        refused = {}
        for name, value in pending.items():
            try:
                registry.set(name, value)
            except ParamError as exc:
                refused[name] = str(exc)
        progress = len(refused) < len(pending)
        pending = {name: values[name] for name in refused} if progress else {}
    return [f"stored {name} not applied: {reason}" for name, reason in refused.items()]


def restore_missions(store: MissionStore, stored: Mapping[int, list[MissionItem]], home: GeoPoint | None = None,
                     fence_max_alt_m: float = 0.0) -> list[str]:
    """Upload each stored list into `store` (a MissionStore) through its own validation; a refused list
    leaves that type empty and gives a warning."""
    warnings = []
    order = [t for t in RESTORE_ORDER if t in stored] + [t for t in stored if t not in RESTORE_ORDER]
    for mission_type in order:
        if not stored[mission_type]:
            continue
        checked = store.upload(mission_type, stored[mission_type], home, fence_max_alt_m)
        if not checked.ok:
            name = MISSION_TYPE_NAMES.get(mission_type, f"type {mission_type}")
            warnings.append(f"stored {name} not restored: {checked.reason}")
    return warnings


def preflight_storage(action: int, storage: Storage, registry: ParamRegistry,
                      defaults: Mapping[str, float]) -> list[str]:
    """MAV_CMD_PREFLIGHT_STORAGE param1 for parameters; returns the warnings for STATUSTEXT.
    PARAM_READ  (0): back to defaults plus what is stored, discarding unsaved changes.
    PARAM_WRITE (1): store the current changes now.
    PARAM_RESET (2): every parameter back to its default, and the store emptied.
    The caller should deny this while armed (as PX4 does): a reset may change the controller."""
    if action == PARAM_READ:
        stored = storage.load_params()
        return storage.take_warnings() + apply_params(registry, {**defaults, **stored})
    if action == PARAM_WRITE:
        storage.save_params(changed_params(registry, defaults))
        return storage.take_warnings()
    if action == PARAM_RESET:
        warnings = apply_params(registry, defaults)
        storage.save_params(changed_params(registry, defaults))
        return warnings + storage.take_warnings()
    raise ValueError(f"PREFLIGHT_STORAGE action {action} unsupported")
