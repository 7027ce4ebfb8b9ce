"""``exoconsole run`` (a session through the real-time runtime, planned by the service layer
like the API's), ``exoconsole faults`` (the fault campaign) and ``exoconsole freeze-sweep``
(a reading frozen at every onset of a session: :mod:`exocore.runtime.freeze_sweep`)."""

from __future__ import annotations

import argparse
import json
import logging
import sys
import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from exocore.catalogue import default_catalogue
from exocore.service import json_default
from exocore.session import ROUTINES, SessionConfig
from exocore.validation import ConfigError, check_range
from server.cli.options import check_output_file, parse_numbers, write_file


def _fault_document(text: str) -> dict[str, Any]:
    """``KIND@T[:MAG[:JOINT[:LEG]]]`` as a fault document (checked where it is read: the errors
    name ``simulator.faults[i].<field>``); a magnitude not given is the kind's default."""
    from exocore.bridges.simulated import DEFAULT_MAGNITUDE, default_duration

    kind, _, rest = text.partition("@")
    if not rest:
        raise ConfigError("--fault", f"--fault {text!r}: write KIND@T[:MAG[:JOINT[:LEG]]]")
    parts = rest.split(":")
    if len(parts) > 4:
        raise ConfigError("--fault", f"--fault {text!r}: write KIND@T[:MAG[:JOINT[:LEG]]]")
    try:
        values = [float(x) for x in parts]
    except ValueError:
        raise ConfigError("--fault", f"--fault {text!r}: T, MAG, JOINT and LEG are numbers"
                          ) from None
    doc: dict[str, Any] = {"kind": kind, "start": values[0],
                           "magnitude": values[1] if len(values) > 1
                           else DEFAULT_MAGNITUDE.get(kind, 0.0),
                           "duration": default_duration(kind)}
    if len(values) > 2:
        doc["joint"] = values[2]  # a whole number 0 or 1, refused otherwise (not truncated)
    if len(values) > 3:
        doc["leg"] = values[3]  # the session's leg: 0 first (left of both), 1 right of both
    return doc


def _faults(texts: Sequence[str]) -> Any:
    """The ``--fault`` flags as fault injections; errors name ``simulator.faults[i]``."""
    from exocore.bridges.simulated import SimulatorBridgeConfig

    sim = SimulatorBridgeConfig.from_dict({"faults": [_fault_document(t) for t in texts]},
                                          path="simulator")
    return sim.faults


def _wait_session_time(session: Any, seconds: float, pace: str) -> None:
    """Pump until ``seconds`` [s] of session time from now: the wall clock's at the real-time
    pace; at the fast pace the loop's own periods, which run several times faster than the
    wall clock (``--estop-at 5`` measured on the wall clock landed 17.6 s into a fast
    session)."""
    if pace != "fast":
        t_end = time.monotonic() + seconds
        session.pump(until=lambda: time.monotonic() >= t_end)
        return
    from exocore.runtime.channels import PERIOD

    sp = session.process
    session.pump(until=lambda: sp.rate_hz > 0)
    status, k0 = sp.status, sp.status[PERIOD]
    periods = round(seconds * sp.rate_hz)
    session.pump(until=lambda: status[PERIOD] - k0 >= periods)


def _wait_estop_seen(session: Any) -> None:
    """Pump until the loop has taken an e-stop (or ended)."""
    from exocore.runtime.channels import ESTOP_SEEN

    status = session.process.status
    session.pump(until=lambda: status[ESTOP_SEEN] >= 0)


def _send_unless_ended(session: Any, command: str, at: float | None = None) -> None:
    """Send ``command`` (scheduled at session time ``at`` when given); if the loop has ended
    by then (a fast-pace stop finishes and the loop exits before ``--ack-after``), say so
    instead of failing with a broken pipe."""
    try:
        if at is None:
            session.send(command)
        else:
            session.process.send(command, at=at)
    except (BrokenPipeError, OSError):
        sys.stderr.write(f"exoconsole: {command} not sent: the session had already ended\n")


def cmd_run(args: argparse.Namespace) -> int:
    from exocore.runtime.session_runtime import build_parts
    from exocore.service import RuntimeSession, SessionRequest, plan_runtime

    check_range("--duration", args.duration, 0.5, 3600.0, "s")
    limits: dict[str, Any] = {}
    if args.torque_cap is not None:
        limits["torque_cap"] = list(parse_numbers(args.torque_cap, "--torque-cap",
                                                  "limits.torque_cap", (2,),
                                                  "two values T1,T2 [N·m]"))
    if args.plant == "sea" and args.routine != "gait":
        raise ConfigError("--plant", "--plant sea is the hip–knee gait exoskeleton's series "
                                     "elastic joints: give --routine gait")
    request = SessionRequest(routine=args.routine, controller=args.controller,
                             duration=args.duration, legs=args.legs, pace=args.pace,
                             options={"plant": args.plant},
                             simulator={"faults": [_fault_document(f) for f in args.fault]},
                             limits=limits, exit_when_latched=True)
    planned = plan_runtime(request, catalogue=default_catalogue())
    session = RuntimeSession(planned.runtime)
    if args.estop_at is not None:
        _, plan = build_parts(session.config)
        check_range("--estop-at", args.estop_at, 0.0, plan.duration, "s")
    if args.ack_after is not None:
        if args.estop_at is None:
            raise ConfigError("--ack-after", "--ack-after S acknowledges the e-stop of "
                                             "--estop-at T: give both")
        check_range("--ack-after", args.ack_after, 0.0, 3600.0, "s")
    if args.save is not None:
        check_output_file(args.save, "--save")
    with session:
        session.start()
        session.send("start")
        if args.estop_at is not None:
            # Scheduled and sent at once, so the loop applies it in the very period
            # --estop-at after the start at either pace: watching the session's time from
            # here would land it late by the polling (the fast-pace loop runs ahead of the
            # wall clock).
            _send_unless_ended(session, "estop", at=args.estop_at)
            if args.ack_after is not None:
                _wait_estop_seen(session)
                _wait_session_time(session, args.ack_after, args.pace)
                _send_unless_ended(session, "acknowledge")
        session.pump(timeout=args.duration * 3 + 120.0)
        report = session.summary()
        _, flight = session.process.flight.read()
        samples = session.recorded()
    if args.save is not None:
        report_text = np.array(json.dumps(report))
        write_file(args.save, lambda fh: np.savez_compressed(fh, samples=samples, flight=flight,
                                                             report=report_text))
    if args.json:
        json.dump(report, sys.stdout, indent=2)
        sys.stdout.write("\n")
    else:
        out = report["outcome"] or {}
        sys.stdout.write(f"states: {' → '.join(report['states'])}\n"
                         f"ended {out.get('state')} (fault: {out.get('fault')}"
                         f"{'; ' + out['message'] if out.get('message') else ''}), "
                         f"{report['samples']} samples recorded, lateness p99.9 "
                         f"{report['lateness_us']['p99_9']:.0f} µs\n"
                         + "".join(f"{n}: {x['samples']} samples, ended {x['end_state']}"
                                   f", stop period {x['stop_period']}\n"
                                   for n, x in report["legs"].items())
                         + f"skipped periods: {report['skipped_periods']['count']} in "
                         f"{len(report['skipped_periods']['gaps'])} gaps\n")
        if report["loop_health"]["poor"]:
            sys.stdout.write(report["loop_health"]["message"] + "\n")
        for command, reason in out.get("refusals", ()):
            sys.stdout.write(f"refused {command}: {reason}\n")
        stopped = np.flatnonzero(samples["fault"] != 0) if samples.size else np.empty(0)
        if args.estop_at is not None and stopped.size:
            # How far the leg moved in the second after the stop latched (a dropped leg
            # moves tens of degrees; a controlled stop a few).
            mine = samples[samples["leg"] == samples["leg"][stopped[0]]]  # one leg's samples
            t0 = samples["t"][stopped[0]]
            after = mine["q"][(mine["t"] >= t0) & (mine["t"] <= t0 + 1.0)]
            moved = np.degrees(np.abs(after - after[0]).max(axis=0))
            sys.stdout.write("moved in the second after the stop: " + ", ".join(
                f"joint {j + 1} {m:.1f}°" for j, m in enumerate(moved)) + "\n")
    return 0


def cmd_faults(args: argparse.Namespace) -> int:
    from exocore.runtime.campaign import (
        bilateral_session,
        campaign_table,
        run_campaign,
        run_full_campaign,
    )

    check_range("--duration", args.duration, 2.0, 600.0, "s")
    faults = _faults(args.fault)
    if faults:
        session = bilateral_session(args.duration) if args.legs == "both" else \
            SessionConfig(duration=args.duration, lead_in=2.0, lead_out=2.0)
        rows = run_campaign(faults, session)
    else:
        rows = run_full_campaign(signals=args.signals, duration=args.duration)
    if args.json:
        json.dump({"campaign": "simulator bridge (fast pace: ACL, one leg; gait, both legs), "
                               "emulated MX-106 (real time)", "rows": rows},
                  sys.stdout, indent=2, default=json_default)
        sys.stdout.write("\n")
    else:
        sys.stdout.write(campaign_table(rows))
    return 0



def add_parser(sub: Any) -> None:
    """The ``run`` subcommand."""
    run = sub.add_parser("run", help="run a session through the real-time runtime (its own "
                                     "process, supervisor, simulator bridge) and report it")
    run.add_argument("--routine", choices=ROUTINES, default="acl")
    run.add_argument("--controller", choices=default_catalogue().names, default=None)
    run.add_argument("--duration", type=float, default=10.0, help="routine duration [s]")
    run.add_argument("--pace", choices=("realtime", "fast"), default="realtime")
    run.add_argument("--legs", choices=("left", "right", "both"), default="right",
                     help="the leg, or both legs (one loop drives both in the same period)")
    run.add_argument("--plant", choices=("rigid", "sea"), default="rigid",
                     help="the simulated joints: rigid, or paper 001's series elastic "
                          "actuators (gait; a motor and a link encoder per joint)")
    run.add_argument("--fault", action="append", default=[], metavar="KIND@T[:MAG[:JOINT[:LEG]]]",
                     help="inject a simulator fault at session time T [s]: "
                          "encoder_freeze, nan, dropped_link, slow_replies, spasm, "
                          "stalled_loop, estop_button (MAG: s or N·m)")
    run.add_argument("--estop-at", type=float, default=None, metavar="T",
                     help="e-stop T seconds of session time after the start, in that very "
                          "period (at the fast pace: simulated seconds)")
    run.add_argument("--ack-after", type=float, default=None, metavar="S",
                     help="with --estop-at: send acknowledge S seconds after the e-stop "
                          "(refused while the controlled stop still holds the leg; not sent, "
                          "and said, if the session has ended by then)")
    run.add_argument("--torque-cap", default=None, metavar="T1,T2",
                     help="per-patient torque cap per joint [N·m]")
    run.add_argument("--save", default=None, metavar="FILE.npz", help="every recorded sample")
    run.add_argument("--json", action="store_true")
    run.set_defaults(func=cmd_run)


def add_faults_parser(sub: Any) -> None:
    """The ``faults`` subcommand."""
    faults = sub.add_parser("faults", help="fault campaign: inject each simulator fault into a "
                                           "session and report how it ended")
    faults.add_argument("--fault", action="append", default=[],
                        metavar="KIND@T[:MAG[:JOINT[:LEG]]]",
                        help="faults to inject, one session each (default: every kind at 8 s)")
    faults.add_argument("--duration", type=float, default=12.0, help="routine duration [s]")
    faults.add_argument("--legs", choices=("one", "both"), default="one",
                        help="with --fault: one leg (ACL) or both legs (gait)")
    faults.add_argument("--signals", action="store_true",
                        help="also the signal drill (group SIGTERM/SIGHUP/SIGINT, SIGKILL "
                             "of each process) against the emulated MX-106 (P1 and P2) and "
                             "the knee's CiA 402 drive on the emulated bench: a few minutes")
    faults.add_argument("--json", action="store_true")
    faults.set_defaults(func=cmd_faults)


def cmd_freeze_sweep(args: argparse.Namespace) -> int:
    from exocore.runtime.freeze_sweep import freeze_summary, sweep_freezes

    check_range("--every", args.every, 0.01, 60.0, "s")
    check_range("--watch", args.watch, 0.05, 10.0, "s")
    controller = args.controller or ("hybrid" if args.routine == "acl" else "antsmc")
    session = SessionConfig(routine=args.routine, controller=controller)
    # Every fork ends in the fault it is there to provoke: its warning says nothing here.
    logging.getLogger("exocore.runtime.loop").setLevel(logging.ERROR)
    rows = sweep_freezes(session, every=args.every, watch=args.watch)
    summary = freeze_summary(rows)
    doc = {"routine": args.routine, "controller": controller, "every_s": args.every,
           "watch_s": args.watch, **summary,
           "rows": [{"onset_s": r.onset, "joint": r.joint, "detected_after_s": r.detected_after,
                     "travel_rad": r.travel, "fault": r.fault} for r in rows]}
    if args.json:
        json.dump(doc, sys.stdout, indent=2, default=json_default)
        sys.stdout.write("\n")
        return 0
    worst = summary.get("worst_travel_at", {})
    sys.stdout.write(
        f"{args.routine} ({controller}): {summary['onsets']} onsets every {args.every:g} s, "
        f"{summary.get('caught', 0)} caught; worst true travel "
        f"{summary.get('worst_travel_deg', 0.0):.2f}° (joint {worst.get('joint')} frozen at "
        f"{worst.get('onset_s', 0.0):.2f} s, caught after "
        f"{worst.get('detected_after_s', float('nan')):.3f} s); detection p50 "
        f"{summary.get('detected_after_s', {}).get('p50', float('nan')):.3f} s, max "
        f"{summary.get('detected_after_s', {}).get('max', float('nan')):.3f} s\n")
    return 0


def add_freeze_sweep_parser(sub: Any) -> None:
    """The ``freeze-sweep`` subcommand."""
    sweep = sub.add_parser("freeze-sweep", help="freeze each joint's reading at every onset of "
                                                "a session and report the true travel until "
                                                "the supervisor caught it")
    sweep.add_argument("--routine", choices=ROUTINES, default="acl")
    sweep.add_argument("--controller", choices=default_catalogue().names, default=None,
                       help="default: hybrid (acl), antsmc (gait)")
    sweep.add_argument("--every", type=float, default=0.25, help="onset spacing [s]")
    sweep.add_argument("--watch", type=float, default=2.0,
                       help="how long each frozen fork runs at most [s]")
    sweep.add_argument("--json", action="store_true")
    sweep.set_defaults(func=cmd_freeze_sweep)
