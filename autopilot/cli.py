"""`tri-autopilot`: the 500 Hz attitude loop and MAVLink server."""
from __future__ import annotations

import argparse
import json
import sys

from .control import CONTROLLERS
from .daemon import add_daemon_arguments, check_spin, parse_assignment, stderr_log, stop_on_signals
from .control.profiles import ProfileError, load_profile
from .estimator import ESTIMATORS
from .loop import Autopilot
from .storage import Storage, default_storage_dir
from .mavio import EndpointError, EndpointSpec, UdpLink, parse_endpoint, parse_hostport

DEFAULT_GCS = ["udpout:127.0.0.1:14550", "udpout:127.0.0.1:14540"]


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="tri-autopilot",
                                description="Tilt tri-rotor SITL autopilot: FTC/SMC attitude loop + MAVLink server.")
    p.add_argument("--sim", default="127.0.0.1:4560", help="HOST:PORT of tri-sim (default 127.0.0.1:4560)")
    p.add_argument("--gcs", action="append", default=None, metavar="ENDPOINT",
                   help="GCS endpoint, repeatable: udpout:HOST:PORT (we speak first) or udpin:HOST:PORT "
                        "(we listen). Default: udpout:127.0.0.1:14550 and udpout:127.0.0.1:14540")
    p.add_argument("--gcs-batched", action="append", default=[], metavar="ENDPOINT",
                   help="a GCS endpoint as --gcs whose stream telemetry goes out batched, datagrams of up to 1400 "
                        "bytes (as PX4 fills its network buffer; the last waits up to 4 ms for more): for clients that read every frame of a "
                        "datagram (tri-gcs, QGroundControl, MAVSDK), not mavutil (pymavlink, MAVProxy), which falls "
                        "behind at lockstep speed; given alone, it replaces the default GCS endpoints")
    p.add_argument("--controller", choices=CONTROLLERS, default=None,
                   help="ftc: the paper's FTC; smc: the paper's baseline; ftc_wls: physical FTC; ftc_relaxed: "
                        "physical FTC that gives up yaw and flies on after a stuck servo "
                        "(default: the airframe's, [defaults] in its TOML: tri1 ftc_relaxed, paper ftc)")
    p.add_argument("--airframe", default="tri1", help="tri1, paper or FILE.toml (default tri1, as tri-sim)")
    p.add_argument("--estimator", choices=ESTIMATORS, default=None,
                   help="mahony: filter HIL_SENSOR; truth: the sim's HIL_STATE_QUATERNION (default: the airframe's)")
    mode = p.add_mutually_exclusive_group()
    mode.add_argument("--lockstep", dest="lockstep", action="store_true", default=True,
                      help="one control step per sensor packet (default; pair with tri-sim --lockstep)")
    mode.add_argument("--realtime", dest="lockstep", action="store_false", help="own 500 Hz timer")
    p.add_argument("--signing-key", default=None, metavar="HEX",
                   help="MAVLink 2 signing key (64 hex digits): unsigned commands and parameter writes are refused")
    p.add_argument("--param", action="append", default=[], metavar="NAME=VALUE", help="set a parameter at start")
    p.add_argument("--storage", default=None, metavar="DIR",
                   help="where parameters and missions persist across restarts (default: AIRFRAME/ under "
                        "$TRI_FTC_STORAGE, else $XDG_STATE_HOME/tri-ftc, else ~/.local/state/tri-ftc)")
    p.add_argument("--stats-json", default=None, metavar="FILE", help="write loop timing statistics here on exit")
    add_daemon_arguments(p)
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    log = stderr_log("tri-autopilot", args.quiet)
    try:
        key = None
        if args.signing_key is not None:
            try:
                key = bytes.fromhex(args.signing_key)
            except ValueError:
                raise ValueError("--signing-key must be 64 hex digits") from None
            if len(key) != 32:
                raise ValueError("--signing-key must be 32 bytes (64 hex digits)")
        check_spin(args.spin_us)
        settings = [parse_assignment(item) for item in args.param]
        profile = load_profile(args.airframe)
        controller = args.controller or profile.defaults.controller
        estimator = args.estimator or profile.defaults.estimator
        host, port = parse_hostport(args.sim)
        sim_link = UdpLink(EndpointSpec("udpout", host, port), 1, 1, connected=True)  # the sim answers from it
        batched = [UdpLink(parse_endpoint(e), 1, 1) for e in args.gcs_batched]
        plain = args.gcs or ([] if batched else DEFAULT_GCS)
        gcs_links = [UdpLink(parse_endpoint(e), 1, 1) for e in plain] + batched
        storage = Storage(args.storage or default_storage_dir() / profile.airframe.name)  # one set per airframe
        ap = Autopilot(profile, sim_link, gcs_links, controller=controller, lockstep=args.lockstep,
                       estimator=estimator, signing_key=key, log=log, spin_s=args.spin_us * 1e-6, storage=storage,
                       batched_gcs=batched)
        for name, value in settings:
            ap.params.set(name, value)
    except (ProfileError, EndpointError, ValueError, OSError) as exc:
        print(f"tri-autopilot: error: {exc}", file=sys.stderr)
        return 2

    stop_on_signals(lambda: setattr(ap, "running", False))
    for text in ap.storage_warnings:
        log(f"storage: {text}")
    log(f"storage {storage.directory}, controller {controller}, estimator {estimator}, airframe {profile.airframe.name}, sim {host}:{port}, "
        f"GCS {', '.join(str(g.spec) for g in gcs_links)}, {'lockstep' if args.lockstep else 'real time'}")
    ap.fetch_sim_parameters()
    try:
        ap.run()
    finally:
        if args.stats_json:
            with open(args.stats_json, "w") as fh:
                json.dump(ap.stats.summary(), fh)
        log(f"stopped at sim t={ap.time_usec() / 1e6:.3f}s")
        for link in [sim_link, *gcs_links]:
            link.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
