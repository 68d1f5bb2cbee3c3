"""`tri-sim`: the plant simulator daemon."""
from __future__ import annotations

import argparse
import sys

from autopilot.control.profiles import ProfileError, load_profile
from autopilot.daemon import add_daemon_arguments, stderr_log, stop_on_signals
from autopilot.mavio import SIM_COMPONENT_ID, EndpointError, EndpointSpec, UdpLink, parse_hostport

from .dynamics import PLANTS
from .faults import FaultSet
from .link import SimServer
from .scenario import ScenarioError, load_scenario
from .world import World, WorldConfig



def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="tri-sim", description="Tilt tri-rotor plant simulator (MAVLink HIL over UDP).")
    p.add_argument("--plant", choices=PLANTS, default=None,
                   help="ideal: the paper's eq 15 model; stand: 3-DOF gimbal testbed; free: 6-DOF flight "
                        "(default: the scenario's, else ideal)")
    p.add_argument("--airframe", default=None, help="paper, tri1 or FILE.toml (default: the scenario's, else paper)")
    p.add_argument("--bind", default="127.0.0.1:4560", help="UDP HOST:PORT to listen on for the autopilot")
    mode = p.add_mutually_exclusive_group()
    mode.add_argument("--lockstep", dest="lockstep", action="store_true", default=True,
                      help="step only on the autopilot's reply: deterministic, as fast as both allow (default)")
    mode.add_argument("--realtime", dest="lockstep", action="store_false", help="pace to the wall clock")
    p.add_argument("--scenario", default=None, help="scenario TOML: world, noise, disturbance, scheduled faults")
    p.add_argument("--seed", type=int, default=None,
                   help="seed of noise and random disturbance (default: the scenario's, else 0)")
    p.add_argument("--stuck-angle", type=float, default=None, metavar="DEG",
                   help="initial SIM_SRV_STK_DEG: a stuck servo holds this angle (default: where it is)")
    add_daemon_arguments(p)
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    log = stderr_log("tri-sim", args.quiet)
    try:
        scenario = load_scenario(args.scenario) if args.scenario else None
        profile = load_profile(args.airframe or (scenario.airframe if scenario else "paper"))
        if scenario:
            config = scenario.world_config(args.seed)
            if args.plant:
                config.plant = args.plant
            disturbance = scenario.make_disturbance(args.seed)
            faults = FaultSet(scenario.make_sim_faults())
        else:
            config = WorldConfig(plant=args.plant or "ideal", seed=args.seed or 0)
            disturbance, faults = None, None
        config.stuck_angle_deg = args.stuck_angle
        host, port = parse_hostport(args.bind)
        link = UdpLink(EndpointSpec("udpin", host, port), 1, SIM_COMPONENT_ID)
    except (ProfileError, ScenarioError, EndpointError, ValueError, OSError) as exc:
        print(f"tri-sim: error: {exc}", file=sys.stderr)
        return 2
    world = World(profile.airframe, config, disturbance, faults)
    server = SimServer(world, link, lockstep=args.lockstep, log=log, spin_s=args.spin_us * 1e-6)

    stop_on_signals(lambda: setattr(server, "running", False))
    log(f"{config.plant} plant, airframe {profile.airframe.name}, {'lockstep' if args.lockstep else 'real time'}, "
        f"listening on {host}:{port}")
    try:
        (server.run_lockstep if args.lockstep else server.run_realtime)()
    finally:
        log(f"stopped at t={world.t_s:.3f}s after {world.steps} steps; {link.bad_datagrams} bad datagrams ignored")
        link.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
