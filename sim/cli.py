"""`tri-sim`: the plant simulator daemon."""
from __future__ import annotations

import argparse
import sys

from autopilot.control.profiles import ProfileError, load_profile
from autopilot.daemon import add_daemon_arguments, check_spin, parse_assignment, stderr_log, stop_on_signals
from autopilot.geo import DEFAULT_HOME, parse_home
from autopilot.mavio import SIM_COMPONENT_ID, EndpointError, EndpointSpec, UdpLink, parse_hostport

from .dynamics import PLANTS
from .faults import FaultSet
from .link import SimServer
from .scenario import ScenarioError, load_scenario
from .sensors import SensorNoise
from .world import World, WorldConfig



# With no scenario, a physical vehicle on which a fault shows: the tri1 stand with a MEMS-grade IMU
# (the README's live demo: a stuck servo spins it up in yaw, a weak motor tilts it).
DEFAULT_AIRFRAME, DEFAULT_PLANT = "tri1", "stand"
DEFAULT_NOISE = SensorNoise(gyro_rad_s=0.005, accel_m_s2=0.1, mag_gauss=0.005)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="tri-sim", description="Tilt tri-rotor plant simulator (MAVLink HIL over UDP).")
    p.add_argument("--plant", choices=PLANTS, default=None,
                   help="ideal: the paper's eq 15 model; stand: 3-DOF gimbal testbed; free: 6-DOF flight "
                        f"(default: the scenario's, else {DEFAULT_PLANT})")
    p.add_argument("--airframe", default=None,
                   help=f"tri1, paper or FILE.toml (default: the scenario's, else {DEFAULT_AIRFRAME})")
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
    p.add_argument("--home", default=None, metavar="LAT,LON,ALT_M",
                   help="geodetic home of the local NED origin: degrees, degrees, metres AMSL; write "
                        f"--home=-33.9,151.2,20 for a southern one (default: {','.join(map(str, DEFAULT_HOME))})")
    p.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                   help="set a SIM_ parameter at start (repeatable)")
    add_daemon_arguments(p)
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    log = stderr_log("tri-sim", args.quiet)
    try:
        check_spin(args.spin_us)
        settings = [parse_assignment(item) for item in args.param]
        scenario = load_scenario(args.scenario) if args.scenario else None
        profile = load_profile(args.airframe or (scenario.airframe if scenario else DEFAULT_AIRFRAME))
        if scenario:
            config = scenario.world_config(args.seed)
            if args.plant:
                config.plant = args.plant
            disturbance = scenario.make_disturbance(args.seed)
            faults = FaultSet(scenario.make_sim_faults())
        else:
            config = WorldConfig(plant=args.plant or DEFAULT_PLANT, seed=0 if args.seed is None else args.seed,
                                 noise=DEFAULT_NOISE)
            disturbance, faults = None, None
        config.stuck_angle_deg = args.stuck_angle
        if args.home:
            config.home = parse_home(args.home)
        world = World(profile.airframe, config, disturbance, faults)
        host, port = parse_hostport(args.bind)
        link = UdpLink(EndpointSpec("udpin", host, port), 1, SIM_COMPONENT_ID)
        server = SimServer(world, link, lockstep=args.lockstep, log=log, spin_s=args.spin_us * 1e-6)
        for name, value in settings:
            reason = server.set_param(name, value)
            if reason:
                raise ValueError(f"--param {name}={value:g}: {reason}")
    except (ProfileError, ScenarioError, EndpointError, ValueError, OSError) as exc:
        print(f"tri-sim: error: {exc}", file=sys.stderr)
        return 2

    stop_on_signals(lambda: setattr(server, "running", False))
    log(f"{config.plant} plant, airframe {profile.airframe.name}, {'lockstep' if args.lockstep else 'real time'}, "
        f"listening on {host}:{port}")
    try:
        (server.run_lockstep if args.lockstep else server.run_realtime)()
    finally:
        log(f"stopped at t={world.t_s:.3f}s after {world.steps} steps; {link.bad_datagrams} bad datagrams ignored, "
            f"{server.resent} re-sent")
        link.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
