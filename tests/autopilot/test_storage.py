"""Persistent storage: round trips, atomicity under kill -9, bad files as warnings, stored values validated."""
import json
import math
import multiprocessing
import os
import random
import signal
import stat
import time
from pathlib import Path

import pytest

from autopilot.control.profiles import load_profile
from autopilot.flight.geofence import MissionStore
from autopilot.flight.mission import MissionItem
from autopilot.geo import GeoPoint
from autopilot.mavio import mav
from autopilot.params import ParamRegistry, Settings
from autopilot.storage import (PARAM_READ, PARAM_RESET, PARAM_WRITE, Storage, apply_params, changed_params,
                               default_storage_dir, param_values, preflight_storage, restore_missions)

HOME = GeoPoint(47.3977419, 8.5455938, 488.0)
REL = mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT


def registry() -> ParamRegistry:
    return ParamRegistry(load_profile("tri1"), Settings())


def waypoint(seq, north_m, alt_m=10.0, **fields) -> MissionItem:
    values = {"param1": 0.0, "param2": 1.0, "param3": 0.0, "param4": math.nan,
              "x": round((HOME.lat_deg + north_m / 111_320.0) * 1e7), "y": round(HOME.lon_deg * 1e7), "z": alt_m}
    values.update(fields)
    return MissionItem(seq, REL, mav.MAV_CMD_NAV_WAYPOINT, **values)


def fence_circle(radius_m) -> list[MissionItem]:
    return [MissionItem(0, REL, mav.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, param1=radius_m,
                        x=round(HOME.lat_deg * 1e7), y=round(HOME.lon_deg * 1e7))]


def same_items(a: list[MissionItem], b: list[MissionItem]) -> bool:
    """Exact field values and types (repr tells 1 from 1.0 and shows NaN, which == cannot compare)."""
    return [repr(item) for item in a] == [repr(item) for item in b]


# --- round trips -------------------------------------------------------------------------------------
def test_params_round_trip_exactly(tmp_path):
    values = {"FTC_C1_R": 1.2000000476837158, "FTC_EPS": 1e-9, "SP_YAW_DEG": -179.5, "CTL_MODE": 2.0,
              "AF_MASS": 1.3}
    Storage(tmp_path).save_params(values)
    storage = Storage(tmp_path)
    assert storage.load_params() == values
    assert list(storage.load_params()) == list(values)
    assert storage.warnings == []
    doc = json.loads((tmp_path / "params.json").read_text())
    assert doc["format"] == "tri-ftc-params" and doc["version"] == 1


def test_missions_round_trip_every_field(tmp_path):
    mission = [MissionItem(0, REL, mav.MAV_CMD_NAV_TAKEOFF, 1, 0, 0.5, -2.25, 3.0, math.nan, 0, 0, 15.5),
               waypoint(1, 200.0, param3=math.inf, param1=-math.inf),
               MissionItem(2, mav.MAV_FRAME_MISSION, mav.MAV_CMD_DO_JUMP, 0, 1, 1.0, 3.0, 0.0, 0.0, 0, 0, 0.0)]
    fence = fence_circle(123.25)
    Storage(tmp_path).save_missions({0: mission, 1: fence, 2: []})
    storage = Storage(tmp_path)
    loaded = storage.load_missions()
    assert sorted(loaded) == [0, 1, 2] and storage.warnings == []
    assert same_items(loaded[0], mission) and same_items(loaded[1], fence) and loaded[2] == []
    text = (tmp_path / "missions.json").read_text()
    json.loads(text, parse_constant=lambda token: pytest.fail(f"non-standard JSON token {token}"))


def test_a_restart_loses_nothing(tmp_path):
    before = registry()
    defaults = param_values(before)
    before.set("FTC_C2_P", 4.2)
    before.set("CTL_MODE", 2)
    Storage(tmp_path).save_params(changed_params(before, defaults))
    store = MissionStore()
    assert store.upload(1, fence_circle(500.0)).ok and store.upload(0, [waypoint(0, 100.0)]).ok
    Storage(tmp_path).save_missions(store.items)

    after, storage, restored = registry(), Storage(tmp_path), MissionStore()
    assert apply_params(after, storage.load_params()) == []
    assert restore_missions(restored, storage.load_missions(), HOME) == []
    assert param_values(after) == param_values(before)
    assert all(same_items(restored.items[t], store.items[t]) for t in (0, 1, 2))


def test_only_changed_parameters_are_stored():
    reg = registry()
    defaults = param_values(reg)
    assert changed_params(reg, defaults) == {}
    reg.set("FTC_B0", 0.7)
    assert changed_params(reg, defaults) == {"FTC_B0": 0.7}
    reg.set("FTC_B0", defaults["FTC_B0"])
    assert changed_params(reg, defaults) == {}


# --- atomicity ---------------------------------------------------------------------------------------
KILLS = 24
PARAM_VERSIONS = [{f"P{i:05d}": i + 0.25 for i in range(3000)},
                  {f"P{i:05d}": -i - 0.5 for i in range(2200)}]
MISSION_VERSIONS = [{0: [waypoint(i, i * 1.0) for i in range(300)]},
                    {0: [waypoint(i, -i * 1.0, alt_m=20.0) for i in range(200)], 1: fence_circle(900.0)}]
SLOW_FSYNC_S = 0.004


def save_forever(directory: Path) -> None:
    """In the forked child only, fsync is made slow (a slow disk), so that many kills land between
    creating the temp file and renaming it — the moment a non-atomic scheme would be caught out."""
    fast_fsync = os.fsync

    def slow_fsync(fd):
        time.sleep(SLOW_FSYNC_S)
        fast_fsync(fd)

    os.fsync = slow_fsync
    storage = Storage(directory)
    while True:
        for params, missions in zip(PARAM_VERSIONS, MISSION_VERSIONS):
            storage.save_params(params)
            storage.save_missions(missions)


def save_forever_in_place(directory: Path) -> None:
    """The non-atomic writer the test must catch: truncate, then write in pieces."""
    while True:
        for params in PARAM_VERSIONS:
            with open(directory / "params.json", "w") as f:
                json.dump({"format": "tri-ftc-params", "version": 1, "params": params}, f)


def kill_while_saving(directory: Path, writer, seed: int, kills: int = KILLS):
    """Fork `writer`, SIGKILL it at a random moment, `kills` times; yields after each kill."""
    rng = random.Random(seed)
    context = multiprocessing.get_context("fork")  # the child starts saving at once: no interpreter start-up
    for _ in range(kills):
        child = context.Process(target=writer, args=(directory,), daemon=True)
        child.start()
        time.sleep(rng.uniform(0.002, 0.09))
        os.kill(child.pid, signal.SIGKILL)
        child.join()
        assert child.exitcode == -signal.SIGKILL
        yield


def test_kill_9_leaves_a_complete_old_or_new_file(tmp_path):
    Storage(tmp_path).save_params(PARAM_VERSIONS[0])
    Storage(tmp_path).save_missions(MISSION_VERSIONS[0])
    seen, killed_mid_write = set(), 0
    for _ in kill_while_saving(tmp_path, save_forever, seed=20240611):
        killed_mid_write += bool(list(tmp_path.glob(".*.tmp")))
        storage = Storage(tmp_path)  # cleans the killed writer's temp file
        assert list(tmp_path.glob(".*.tmp")) == []
        params, missions = storage.load_params(), storage.load_missions()
        assert storage.warnings == []
        assert params in PARAM_VERSIONS
        version = [i for i, m in enumerate(MISSION_VERSIONS) if m.keys() == missions.keys() and all(
            same_items(m[t], missions[t]) for t in m)]
        assert len(version) == 1
        seen.add((PARAM_VERSIONS.index(params), version[0]))
    assert killed_mid_write >= 1, "no kill landed inside a write: the test proved nothing"
    assert len(seen) >= 2, "the writer never got going"


def test_the_kill_test_catches_a_non_atomic_writer(tmp_path):
    Storage(tmp_path).save_params(PARAM_VERSIONS[0])
    broken = 0
    for _ in kill_while_saving(tmp_path, save_forever_in_place, seed=7, kills=8):
        storage = Storage(tmp_path)
        broken += storage.load_params() not in PARAM_VERSIONS
    assert broken >= 1


def test_the_data_and_the_rename_are_both_fsynced(tmp_path, monkeypatch):
    """What kill -9 cannot show (a power cut): the new data is on disk before the rename, and the rename
    is on disk (the directory fsynced) before save returns."""
    storage = Storage(tmp_path)
    storage.save_params({"A": 1.0})
    synced, real_fsync = [], os.fsync

    def recording_fsync(fd):
        on_disk = json.loads((tmp_path / "params.json").read_text())["params"]
        synced.append((stat.S_ISDIR(os.fstat(fd).st_mode), on_disk))
        real_fsync(fd)

    monkeypatch.setattr(os, "fsync", recording_fsync)
    assert storage.save_params({"A": 2.0})
    assert synced == [(False, {"A": 1.0}), (True, {"A": 2.0})]


# --- bad files ---------------------------------------------------------------------------------------
BAD_CONTENTS = [b"", b"{", b"\xff\xfe\x00garbage", b"[" * 100_000, b"null", b"[1, 2]",
                b'{"format": "tri-ftc-params", "version": 1, "params": {"FTC_B0": 0.7',
                b'{"format": "tri-ftc-params", "version": 2, "params": {}}',
                b'{"format": "tri-ftc-missions", "version": 1, "missions": {}}',
                b'{"format": "tri-ftc-params", "version": 1}',
                b'{"format": "tri-ftc-params", "version": 1, "params": [0.7]}',
                b'{"format": "tri-ftc-missions", "version": 1, "missions": []}']


@pytest.mark.parametrize("content", BAD_CONTENTS, ids=range(len(BAD_CONTENTS)))
def test_a_bad_file_is_a_warning_not_a_crash(tmp_path, content):
    (tmp_path / "params.json").write_bytes(content)
    swapped = content.replace(b"params", b"<swap>").replace(b"missions", b"params").replace(b"<swap>", b"missions")
    (tmp_path / "missions.json").write_bytes(swapped)
    storage = Storage(tmp_path)
    assert storage.load_params() == {}
    assert storage.load_missions() == {}
    assert len(storage.warnings) == 2
    assert "params.json" in storage.warnings[0] and "missions.json" in storage.warnings[1]


def test_missing_files_are_a_first_start(tmp_path):
    storage = Storage(tmp_path / "new" / "dir")
    assert storage.load_params() == {} and storage.load_missions() == {} and storage.warnings == []


def test_an_unreadable_file_is_a_warning(tmp_path):
    (tmp_path / "params.json").mkdir()
    storage = Storage(tmp_path)
    assert storage.load_params() == {}
    assert "params.json unreadable" in storage.warnings[0]


def test_non_finite_and_non_numeric_values_are_dropped(tmp_path):
    (tmp_path / "params.json").write_text(
        '{"format": "tri-ftc-params", "version": 1, "params": {"A": NaN, "B": Infinity, "C": -Infinity, '
        '"D": "1.0", "E": true, "F": 1e999, "G": null, "H": ' + "9" * 400 + ', "OK": 0.5}}')
    storage = Storage(tmp_path)
    assert storage.load_params() == {"OK": 0.5}
    assert [w.split(" = ")[0] for w in storage.warnings] == [f"params.json: {n}" for n in "ABCDEFGH"]


def test_non_finite_values_are_not_saved(tmp_path):
    storage = Storage(tmp_path)
    assert storage.save_params({"A": math.nan, "B": math.inf, "OK": 1.0})
    assert len(storage.warnings) == 2
    assert Storage(tmp_path).load_params() == {"OK": 1.0}


def test_a_bad_item_drops_its_list_only(tmp_path):
    good = fence_circle(50.0)
    Storage(tmp_path).save_missions({0: [waypoint(0, 10.0), waypoint(1, 20.0)], 1: good, 2: good})
    doc = json.loads((tmp_path / "missions.json").read_text())
    doc["missions"]["0"][1]["x"] = 1.5
    del doc["missions"]["2"][0]["z"]
    doc["missions"]["7"] = [{"seq": True}]
    doc["missions"]["rally"] = []
    (tmp_path / "missions.json").write_text(json.dumps(doc))
    storage = Storage(tmp_path)
    loaded = storage.load_missions()
    assert list(loaded) == [1] and same_items(loaded[1], good)
    assert len(storage.warnings) == 4
    assert "mission dropped" in storage.warnings[0] and "x = 1.5" in storage.warnings[0]
    assert "rally dropped" in storage.warnings[1] and "'z'" in storage.warnings[1]


def test_a_failed_save_is_a_warning_and_leaves_no_temp_file(tmp_path):
    (tmp_path / "params.json").mkdir()
    (tmp_path / "params.json" / "keep").write_text("x")
    storage = Storage(tmp_path)
    assert storage.save_params({"A": 1.0}) is False
    assert "params.json not saved" in storage.warnings[0]
    assert list(tmp_path.glob(".*")) == []


# --- stored values meet the same checks as a PARAM_SET -----------------------------------------------
def test_refused_stored_values_keep_the_default():
    reg = registry()
    default_b0 = reg.get("FTC_B0")
    warnings = apply_params(reg, {"FTC_B0": -1.0, "NOPE": 1.0, "FTC_C1_R": 2.0, "CTL_MODE": 0.5})
    assert reg.get("FTC_B0") == default_b0 and reg.get("CTL_MODE") == 0 and reg.get("FTC_C1_R") == 2.0
    assert len(warnings) == 3
    assert "FTC_B0" in warnings[0] and "outside" in warnings[0]
    assert "NOPE" in warnings[1] and "unknown" in warnings[1]
    assert "CTL_MODE" in warnings[2] and "integer" in warnings[2]


def test_order_dependent_cross_checks_are_retried():
    reg = registry()
    assert apply_params(reg, {"FTC_TILT_HI": 45.0, "FTC_TILT_LO": 0.0}) == []
    assert (reg.get("FTC_TILT_LO"), reg.get("FTC_TILT_HI")) == (0.0, 45.0)


def test_stored_missions_pass_the_upload_checks():
    store = MissionStore()
    far = [waypoint(0, 1000.0)]
    warnings = restore_missions(store, {0: far, 1: fence_circle(100.0), 2: [waypoint(1, 0.0)]}, HOME)
    assert same_items(store.items[1], fence_circle(100.0))
    assert store.items[0] == [] and store.items[2] == []
    assert len(warnings) == 2
    assert warnings[0].startswith("stored rally not restored") and "seq" in warnings[0]
    assert warnings[1].startswith("stored mission not restored") and "geofence" in warnings[1]


# --- MAV_CMD_PREFLIGHT_STORAGE -------------------------------------------------------------------------
def test_preflight_storage_write_read_reset(tmp_path):
    reg, storage = registry(), Storage(tmp_path)
    defaults = param_values(reg)
    reg.set("FTC_B0", 0.7)
    assert preflight_storage(PARAM_WRITE, storage, reg, defaults) == []
    reg.set("FTC_B0", 0.6)
    reg.set("FTC_B1", 0.4)
    assert preflight_storage(PARAM_READ, storage, reg, defaults) == []
    assert reg.get("FTC_B0") == 0.7 and reg.get("FTC_B1") == defaults["FTC_B1"]
    assert preflight_storage(PARAM_RESET, storage, reg, defaults) == []
    assert param_values(reg) == defaults and Storage(tmp_path).load_params() == {}
    with pytest.raises(ValueError):
        preflight_storage(3, storage, reg, defaults)


# --- where -------------------------------------------------------------------------------------------
def test_default_storage_dir_follows_the_environment(monkeypatch, tmp_path):
    monkeypatch.setenv("HOME", str(tmp_path))
    monkeypatch.delenv("TRI_FTC_STORAGE", raising=False)
    monkeypatch.delenv("XDG_STATE_HOME", raising=False)
    assert default_storage_dir() == tmp_path / ".local" / "state" / "tri-ftc"
    monkeypatch.setenv("XDG_STATE_HOME", "relative/ignored")
    assert default_storage_dir() == tmp_path / ".local" / "state" / "tri-ftc"
    monkeypatch.setenv("XDG_STATE_HOME", "/var/xdg")
    assert default_storage_dir() == Path("/var/xdg/tri-ftc")
    monkeypatch.setenv("TRI_FTC_STORAGE", "~/vehicle1")
    assert default_storage_dir() == tmp_path / "vehicle1"
