"""`tri-gcs`: fault injection, parameters, logging, reports and scenarios from the command line."""
from __future__ import annotations

import argparse
import math
import signal
import sys
import time
from functools import partial
from pathlib import Path

from .connection import GcsClient, GcsError, mav

DEFAULT_ENDPOINT = "udpin:0.0.0.0:14550"


def _client(args) -> GcsClient:
    client = GcsClient(args.connect)
    client.wait_heartbeat(args.timeout)
    return client


def _endpoint(text: str) -> str:
    """--connect: checked here, so a typo is one line and not a pymavlink traceback."""
    from autopilot.mavio import EndpointError, parse_endpoint

    kind = text.split(":", 1)[0]
    if kind not in ("udpin", "udpout", "udp", "tcp", "tcpin"):
        raise argparse.ArgumentTypeError(f"'{text}': expected udpin:HOST:PORT, udpout:HOST:PORT or tcp:HOST:PORT")
    try:
        parse_endpoint(text.replace("udp:", "udpin:", 1).replace("tcpin:", "udpin:", 1).replace("tcp:", "udpout:", 1))
    except EndpointError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return text


def _positive(text: str) -> float:
    value = _finite(text)
    if value <= 0:
        raise argparse.ArgumentTypeError(f"must be positive, got {text}")
    return value


def _finite(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: '{text}'") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"must be a finite number, got {text}")
    return value


def cmd_arm(args) -> int:
    client = _client(args)
    arm = args.command == "arm"
    # arming retries while the checks refuse (a second or two after start); then the refusal says which one
    return _result(args.command, client.arm_when_ready(min(args.timeout, 10.0)) if arm else client.arm(False))


def _result(name: str, result) -> int:
    """ACCEPTED on stdout (exit 0); anything else on stderr with the vehicle's own reason (exit 1)."""
    if result.accepted:
        print(f"{name}: {result.describe()}")
        return 0
    fallback = {mav.MAV_RESULT_UNSUPPORTED: "not supported by the vehicle",
                mav.MAV_RESULT_TEMPORARILY_REJECTED: "temporarily rejected (simulator not connected?)",
                mav.MAV_RESULT_FAILED: "failed (the simulator did not answer)"}
    print(f"{name}: {result.name}: {result.reason or fallback.get(result, 'the vehicle gave no reason')}",
          file=sys.stderr)
    return 1


def cmd_flight(args) -> int:
    """takeoff / land / rtl / mode: the mode-free commands and DO_SET_MODE with PX4's numbers."""
    from autopilot.flight.modes import MODE_NAMES

    client = _client(args)
    if args.command == "takeoff":
        return _result("takeoff", client.command(mav.MAV_CMD_NAV_TAKEOFF, (math.nan,) * 6 + (args.alt,)))
    if args.command == "land":
        return _result("land", client.command(mav.MAV_CMD_NAV_LAND, (math.nan,) * 7))
    if args.command == "rtl":
        return _result("rtl", client.command(mav.MAV_CMD_NAV_RETURN_TO_LAUNCH, ()))
    mode = {name.lower(): m for m, name in MODE_NAMES.items()}[args.name]
    return _result(f"mode {args.name}", client.command(mav.MAV_CMD_DO_SET_MODE, (
        mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, mode.main_mode, mode.sub_mode)))


def cmd_inject(args) -> int:
    from . import inject

    client = _client(args)
    if args.fault == "servo-stuck":
        send = partial(inject.servo_stuck, client, args.instance, args.angle)
    elif args.fault == "motor-loss":
        send = partial(inject.motor_loss, client, args.instance, args.factor)
    else:
        send = partial(inject.clear, client)
    return _result(args.fault, send() if args.at is None else inject.at(client, args.at, send))


def cmd_params(args) -> int:
    client = _client(args)
    if args.action == "list":
        for name, value in client.param_list().items():
            print(f"{name:16s} {value:g}")
        return 0
    if args.action == "get":
        print(f"{args.name} {client.param_get(args.name):g}")
        return 0
    echoed, reason = client.param_set(args.name, args.value)
    if reason:
        print(f"{args.name}: {args.value:g} rejected ({reason}); value stays {echoed:g}", file=sys.stderr)
        return 1
    print(f"{args.name} {echoed:g}")
    return 0


def cmd_log(args) -> int:
    from .log import TelemetryLogger, mcap_from_tlog, prepare

    if args.from_tlog:
        source = Path(args.from_tlog)
        if not source.is_file():
            print(f"no such .tlog: {source}", file=sys.stderr)
            return 2
        if Path(args.out).resolve() == source.resolve():
            print(f"--out {args.out} is the .tlog itself: name another file", file=sys.stderr)
            return 2
        skipped: list = []
        count = mcap_from_tlog(source, args.out, skipped)
        if skipped:
            print(f"{source}: {sum(n for _, n in skipped)} bytes in {len(skipped)} place(s) are not .tlog records "
                  f"(the first at byte {skipped[0][0]}); passed over", file=sys.stderr)
        print(f"{count} messages written to {args.out}")
        return 0 if count else 1
    client = _client(args)
    prepare(client, args.rate_hz)
    logger = TelemetryLogger(args.out, args.tlog)
    client.batch_listeners.append(logger.log_batch)
    stop = []
    signal.signal(signal.SIGINT, lambda *_: stop.append(1))
    signal.signal(signal.SIGTERM, lambda *_: stop.append(1))
    end = time.monotonic() + args.duration if args.duration else float("inf")
    print(f"logging to {args.out}" + (f" and {args.tlog}" if args.tlog else "") + "; Ctrl-C to stop", file=sys.stderr)
    try:
        while not stop and time.monotonic() < end:
            client.pump(0.1)
    finally:
        logger.close()
    print(f"{logger.count} messages written to {args.out}")
    return 0


def cmd_report(args) -> int:
    from .log import mcap_from_tlog
    from .report import build_report

    for f in args.logs:
        if not Path(f).is_file():
            raise ValueError(f"log file not found: {f}")
    logs = {}
    for f in map(Path, args.logs):
        if f.suffix == ".tlog":  # its MCAP first, into the report's folder (a kept tri_sitl .tlog, a killed run's)
            Path(args.out).mkdir(parents=True, exist_ok=True)
            mcap_from_tlog(f, Path(args.out) / f"{f.stem}.mcap")
            f = Path(args.out) / f"{f.stem}.mcap"
        logs[f.stem] = f
    report = build_report(logs, Path(args.out), args.name or Path(args.logs[0]).stem, args.fault_at,
                          reference="paper_table1" if args.compare_paper else None)
    print((Path(args.out) / "report.md").read_text())
    print(f"figures: {', '.join(report['figures'])}")
    return 0


def cmd_scenario(args) -> int:
    from .scenario import run_scenario

    report = run_scenario(args.file, args.out, args.controller or None,
                          log=lambda t: print(t, file=sys.stderr, flush=True), inprocess=args.inprocess)
    print((Path(args.out) / "report.md").read_text())
    return 0 if report.get("runs") or report.get("sweep") else 1


def cmd_campaign(args) -> int:
    from .campaign.report import build_campaign_report

    if args.action == "report":
        build_campaign_report(Path(args.dir))
        print((Path(args.dir) / "report.md").read_text())
        return 0
    from .campaign.plan import load_campaign
    from .campaign.runner import run_campaign

    campaign = load_campaign(args.file)
    summary = run_campaign(campaign, Path(args.out), args.workers, args.backend, args.address, args.restart,
                           log=lambda t: print(t, file=sys.stderr, flush=True), equivalence=args.equivalence)
    if summary["interrupted"]:
        return 130
    print((Path(args.out) / "report.md").read_text())
    return 0


def _fraction(text: str) -> float:
    value = _finite(text)
    if not 0.0 <= value <= 1.0:
        raise argparse.ArgumentTypeError(f"must be a fraction in 0..1, got {text}")
    return value


def _workers(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: '{text}'") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be ≥ 1, got {text}")
    return value


def cmd_envelope(args) -> int:
    from .envelope import stuck_angles, write_envelope

    result = write_envelope(args.airframe, Path(args.out), stuck_angles(args.first, args.last, args.step),
                            args.mass_scale, args.yaw_drag_scale, args.wind, args.gyro_range, args.fly, args.workers)
    print((Path(args.out) / "envelope.md").read_text())
    return 0 if result["flyable_deg"] else 1


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="tri-gcs", description="Ground-station tools for tri-ftc (MAVLink 2 over UDP).")
    p.add_argument("--connect", default=DEFAULT_ENDPOINT, type=_endpoint,
                   help="MAVLink endpoint, e.g. udpin:0.0.0.0:14550 (default) or udpout:127.0.0.1:14560")
    p.add_argument("--timeout", type=_positive, default=10.0, help="seconds to wait for the vehicle's heartbeat")
    sub = p.add_subparsers(dest="command", required=True)

    for name, text in (("arm", "arm the vehicle (MAV_CMD_COMPONENT_ARM_DISARM)"), ("disarm", "disarm the vehicle")):
        sub.add_parser(name, help=text).set_defaults(func=cmd_arm)
    t = sub.add_parser("takeoff", help="take off to a height above home (MAV_CMD_NAV_TAKEOFF)")
    t.add_argument("--alt", type=_positive, default=float("nan"), metavar="M",
                   help="height above home, m (default: MIS_TAKEOFF_ALT)")
    t.set_defaults(func=cmd_flight)
    sub.add_parser("land", help="land where the vehicle is (MAV_CMD_NAV_LAND)").set_defaults(func=cmd_flight)
    sub.add_parser("rtl", help="return to launch and land").set_defaults(func=cmd_flight)
    from autopilot.flight.modes import MODE_NAMES

    md = sub.add_parser("mode", help="switch flight mode (DO_SET_MODE with PX4's numbers)")
    md.add_argument("name", choices=sorted(n.lower() for n in MODE_NAMES.values()))
    md.set_defaults(func=cmd_flight)

    inj = sub.add_parser("inject", help="inject or clear a fault (MAV_CMD_INJECT_FAILURE)")
    when = argparse.ArgumentParser(add_help=False)
    when.add_argument("--at", type=_finite, default=None, metavar="S",
                      help="sim time it takes effect at (sets SIM_FLT_AT_S, then 0 again; default: at once)")
    isub = inj.add_subparsers(dest="fault", required=True)
    s = isub.add_parser("servo-stuck", help="stick the rear tilt servo", parents=[when])
    s.add_argument("--instance", type=int, default=1, help="servo instance, 1 = tail tilt")
    s.add_argument("--angle", type=_finite, default=None, metavar="DEG", help="stuck angle (default: where it is)")
    isub.add_parser("clear", help="clear every fault", parents=[when])
    m = isub.add_parser("motor-loss", help="reduce a motor's thrust", parents=[when])
    m.add_argument("--instance", type=int, required=True, help="motor 1..3")
    m.add_argument("--factor", type=_finite, required=True, help="remaining thrust fraction 0..1 (0 = off)")
    inj.set_defaults(func=cmd_inject)

    par = sub.add_parser("params", help="list, get or set parameters")
    psub = par.add_subparsers(dest="action", required=True)
    psub.add_parser("list", help="download all parameters")
    g = psub.add_parser("get", help="read one parameter")
    g.add_argument("name")
    st = psub.add_parser("set", help="write one parameter (the echo is printed)")
    st.add_argument("name")
    st.add_argument("value", type=float, help="the vehicle refuses NaN or out-of-range values and keeps the old one")
    par.set_defaults(func=cmd_params)

    lg = sub.add_parser("log", help="record telemetry to MCAP (+ .tlog)")
    lg.add_argument("--out", required=True, help="FILE.mcap")
    lg.add_argument("--tlog", default=None, help="also write FILE.tlog")
    lg.add_argument("--from-tlog", default=None, metavar="FILE.tlog",
                    help="write --out from this .tlog instead of from a live vehicle (e.g. a tri_sitl test's, "
                         "a killed scenario run's, MAVProxy's or QGroundControl's)")
    lg.add_argument("--duration", type=_positive, default=None, help="wall seconds (default: until Ctrl-C)")
    lg.add_argument("--rate-hz", type=_positive, default=500.0, help="stream rate to request (default 500)")
    lg.set_defaults(func=cmd_log)

    rp = sub.add_parser("report", help="Table 1 metrics and figures from MCAP logs")
    rp.add_argument("logs", nargs="+", help="one MCAP (or .tlog) per controller, named after it (ftc.mcap, smc.mcap)")
    rp.add_argument("--out", required=True, help="output directory")
    rp.add_argument("--fault-at", type=_positive, default=None, metavar="S",
                    help="fault time in sim seconds (default: from the log's STATUSTEXT)")
    rp.add_argument("--name", default=None, help="title of the report")
    rp.add_argument("--compare-paper", action="store_true",
                    help="set the paper's Table 1 beside ours (for logs of the paper's own experiment)")
    rp.set_defaults(func=cmd_report)

    sc = sub.add_parser("scenario", help="run a scenario end to end")
    ssub = sc.add_subparsers(dest="action", required=True)
    r = ssub.add_parser("run", help="start sim + autopilot, fly, inject, log, report")
    r.add_argument("file", help="scenario TOML")
    r.add_argument("--out", required=True, help="output directory")
    r.add_argument("--controller", action="append", default=None, help="only this controller (repeatable)")
    r.add_argument("--inprocess", action="store_true",
                   help="no processes or sockets: plant and law in one loop, several times faster (for sweeps)")
    sc.set_defaults(func=cmd_scenario)

    cp = sub.add_parser("campaign", help="fault campaigns: thousands of in-process cases, a sample over UDP")
    csub = cp.add_subparsers(dest="action", required=True)
    cr = csub.add_parser("run", help="fly every case of a campaign file (resumes what DIR already has)")
    cr.add_argument("file", help="campaign TOML, or the name of a shipped one (campaign_stuck_servo)")
    cr.add_argument("--out", required=True, help="output directory (results.parquet, report.md, figures)")
    cr.add_argument("--workers", type=_workers, default=None, help="local processes (default: one per core)")
    cr.add_argument("--backend", choices=("local", "ray"), default="local",
                    help="local process pool (default) or a Ray cluster (pip install 'tri-ftc[cluster]')")
    cr.add_argument("--address", default=None,
                    help="Ray: 'auto' (the cluster this machine is in) or HOST:PORT; default starts a local Ray")
    cr.add_argument("--equivalence", type=_fraction, default=None,
                    help="fraction re-flown over UDP between processes (default: the file's, else 0.01)")
    cr.add_argument("--restart", action="store_true", help="discard what DIR holds and start over")
    crep = csub.add_parser("report", help="rebuild report.md and the figures from DIR's results.parquet")
    crep.add_argument("dir", help="a campaign's output directory")
    cp.set_defaults(func=cmd_campaign)

    ev = sub.add_parser("envelope", help="predicted relaxed-hover envelope with the tail servo stuck (no vehicle)")
    ev.add_argument("--airframe", default="tri1", help="an airframe with a [[rotors]] table (default tri1)")
    ev.add_argument("--out", required=True, help="output directory (envelope.json, .md, .png)")
    ev.add_argument("--from", dest="first", type=_finite, default=-30.0, metavar="DEG", help="first stuck angle (-30)")
    ev.add_argument("--to", dest="last", type=_finite, default=30.0, metavar="DEG", help="last stuck angle (30)")
    ev.add_argument("--step", type=_positive, default=2.0, metavar="DEG", help="stuck angle step (2)")
    ev.add_argument("--mass-scale", type=_positive, default=1.0, help="the vehicle's mass × this (1)")
    ev.add_argument("--yaw-drag-scale", type=_positive, default=1.0, help="the yaw drag × this (1)")
    ev.add_argument("--wind", type=_finite, default=0.0, metavar="M_S", help="steady wind speed (0)")
    ev.add_argument("--gyro-range", type=_positive, default=2000.0, metavar="DEG_S", help="gyro full scale (2000)")
    ev.add_argument("--fly", action="store_true",
                    help="also fly every angle in-process (scenarios/hover_stuck.toml) and set it beside the prediction")
    ev.add_argument("--workers", type=int, default=None, help="processes for --fly (default: one per core)")
    ev.set_defaults(func=cmd_envelope)
    return p


def _terminate(*_):
    raise KeyboardInterrupt  # SIGTERM unwinds like Ctrl-C: every started process is reaped


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.command in ("scenario", "campaign"):
        signal.signal(signal.SIGTERM, _terminate)
    try:
        return args.func(args)
    except GcsError as exc:
        print(f"tri-gcs: error: {exc}", file=sys.stderr)
        return 1
    except (ValueError, OSError) as exc:
        print(f"tri-gcs: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("tri-gcs: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
