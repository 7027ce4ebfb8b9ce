"""The ``exoconsole`` command line.

    exoconsole simulate --routine acl|gait --controller NAME [...] [--json]
    exoconsole run --routine acl [--pace realtime|fast] [--fault KIND@T[:MAG]] [--json]
    exoconsole faults [--fault KIND@T[:MAG]] [--json]
    exoconsole bench [sim|loop|estop] [--json]
    exoconsole controllers
    exoconsole reproduce [--out DIR] [--quick] [--json]
    exoconsole sweep --routine gait --controller NAME --patients N [--out DIR] [--json]

JSON output is SI (rad, rad/s, N·m, s) unless a field's name says otherwise (``*_deg``).
Bad input exits with status 2 and one line naming the field and its allowed range.
"""

from __future__ import annotations

import argparse
import csv
import json
import logging
import math
import os
import statistics
import sys
import time
from collections.abc import Sequence
from dataclasses import replace
from typing import Any

import numpy as np

from exocore.catalogue import default_catalogue
from exocore.models.joint_effects import BacklashParams, Delays, FrictionParams, JointEffects
from exocore.session import (
    DEFAULT_CONTROLLER,
    PLANTS,
    ROUTINES,
    SENSOR_PRESETS,
    USERS,
    SessionConfig,
    SessionResult,
    build_session,
    controller_catalogue,
    paper_config,
    run_session,
    simulate_plan,
)
from exocore.tables import load_force_table
from exocore.validation import ConfigError, check_range
from server import cli_sweep
from server.cli_reproduce import add_parser as add_reproduce_parser
from server.options import parse_gain

log = logging.getLogger("exoconsole")


def _read_disturbance_csv(path: str) -> tuple[tuple[float, float, float], ...]:
    """Rows ``t_s, d1_Nm, d2_Nm`` (a header line is skipped if it is not numeric)."""
    rows: list[tuple[float, float, float]] = []
    with open(path, newline="", encoding="utf-8") as fh:
        for i, row in enumerate(csv.reader(fh)):
            if not row or row[0].lstrip().startswith("#"):
                continue
            try:
                t, d1, d2 = (float(x) for x in row[:3])
            except ValueError as exc:
                if i == 0:
                    continue  # header
                raise ConfigError("disturbance_csv",
                                  f"{path}:{i + 1}: expected t_s, d1_Nm, d2_Nm numbers") from exc
            rows.append((t, d1, d2))
    return tuple(rows)


def save_samples(result: SessionResult, path: str) -> None:
    """Every recorded sample, per leg, in one .npz (SI; names say what each array is)."""
    arrays: dict[str, np.ndarray] = {}
    for leg, r in result.results.items():
        for name in ("t", "x", "measured", "acceleration", "ref", "tau_cmd", "tau",
                     "disturbance", "internals"):
            arrays[f"{leg}/{name}"] = getattr(r, name)
        arrays[f"{leg}/internal_names"] = np.array(r.internal_names)
        arrays[f"{leg}/state_names"] = np.array(r.state_names)
        if r.interaction.size:  # only with a virtual user
            arrays[f"{leg}/interaction"] = r.interaction
            arrays[f"{leg}/interaction_measured"] = r.interaction_measured
    arrays["summary_json"] = np.array(json.dumps(result.summary(), default=_json_default))
    savez: Any = np.savez_compressed  # numpy's stub types **arrays as its bool keyword
    savez(path, **arrays)


#: Optional CLI arguments that map one-to-one onto SessionConfig fields.
_OPTIONAL_FIELDS = ("repetitions", "duration", "uncertainty", "disturbance", "cycle_duration",
                    "amplitude", "window_start", "substeps")


def _session_config(args: argparse.Namespace) -> SessionConfig:
    common: dict[str, Any] = {"gains": dict(parse_gain(g) for g in args.gain),
                              "seed": args.seed, "legs": args.legs}
    common.update({name: getattr(args, name) for name in _OPTIONAL_FIELDS
                   if getattr(args, name) is not None})
    if args.disturbance_csv is not None:
        common["disturbance"] = "table"
        common["disturbance_table"] = _read_disturbance_csv(args.disturbance_csv)
    if args.sensors is not None:
        common["sensor"] = SENSOR_PRESETS[args.sensors]
    controller = args.controller or DEFAULT_CONTROLLER[args.routine]
    if args.paper_conditions:
        return paper_config(args.routine, controller, **common)
    common.update(routine=args.routine, controller=controller)
    return SessionConfig(**common)


def _print_table(summary: dict[str, Any], out: Any) -> None:
    m = summary["metrics"]
    cfg = summary["config"]
    w = m["window"]
    out.write(f"exoconsole simulate: {cfg['routine']} routine, {cfg['controller']} controller, "
              f"{summary['device']} device, {summary['duration']:.2f} s simulated\n")
    out.write(f"metrics window: {w['name']}, {w['start']:.3f}–{w['end']:.3f} s\n\n")
    head = (f"{'joint':<12}{'MAE °':>10}{'RMSE °':>10}{'std °':>10}{'max °':>10}"
            f"{'τ peak N·m':>12}{'τ rms N·m':>11}{'sat %':>8}{'chatter N·m/s':>15}\n")
    out.write(head)
    for name, j in m["joints"].items():
        out.write(f"{name:<12}{j['mae_deg']:>10.4f}{j['rmse_deg']:>10.4f}{j['std_deg']:>10.4f}"
                  f"{j['max_abs_deg']:>10.4f}{j['torque_peak']:>12.3f}{j['torque_rms']:>11.3f}"
                  f"{100 * j['saturation_fraction']:>8.2f}{j['chattering']:>15.1f}\n")
    for leg, info in summary["legs"].items():
        if info["diverged"]:
            out.write(f"\nwarning: leg {leg} diverged after {info['completed']} samples\n")


def _numbers(text: str, flag: str, field: str, counts: tuple[int, ...],
             shape: str) -> tuple[float, ...]:
    """Comma-separated numbers of a flag, refused (naming ``field``) unless there are
    ``counts`` of them."""
    parts = [p.strip() for p in text.split(",")]
    try:
        values = tuple(float(p) for p in parts)
    except ValueError:
        raise ConfigError(field, f"{flag} expects {shape} (numbers), got {text!r}") from None
    if len(values) not in counts:
        raise ConfigError(field, f"{flag} expects {shape}, got {len(values)} value(s)")
    return values


def _prefixed(prefix: str, build: Any) -> Any:
    """``build()``, its ConfigError renamed ``prefix.field`` (the message names the flag)."""
    try:
        return build()
    except ConfigError as err:
        raise ConfigError(f"{prefix}.{err.field}", f"{prefix}: {err}") from err


def _plant_options(args: argparse.Namespace, config: SessionConfig) -> SessionConfig:
    """The plant, user and force-reference flags of ``simulate`` applied to ``config``."""
    changes: dict[str, Any] = {}
    if args.plant is not None:
        changes["plant"] = args.plant
    if args.measure is not None:
        changes["sensor"] = replace(config.sensor, measure=args.measure)
    if args.user is not None:
        changes["user"] = args.user
    for flag, name in (("user_stiffness", "user_stiffness"), ("user_damping", "user_damping")):
        text = getattr(args, flag)
        if text is not None:
            changes[name] = _numbers(text, f"--{flag.replace('_', '-')}", name, (2,),
                                     "two values, joint 1,joint 2")
    for flag, name in (("user_support", "user_gravity_support"),
                       ("intention_phase", "intention_phase"),
                       ("intention_amplitude", "intention_amplitude")):
        text = getattr(args, flag)
        if text is not None:
            changes[name] = _numbers(text, f"--{flag.replace('_', '-')}", name, (1,),
                                     "one number")[0]
    friction, backlash = config.effects.friction, config.effects.backlash
    if args.friction is not None:
        v = _numbers(args.friction, "--friction", "effects.friction", (2, 4),
                     "COULOMB,VISCOUS (both joints) or COULOMB1,COULOMB2,VISCOUS1,VISCOUS2")
        c, d = ((v[0], v[0]), (v[1], v[1])) if len(v) == 2 else ((v[0], v[1]), (v[2], v[3]))
        friction = _prefixed("effects.friction",
                             lambda: FrictionParams(coulomb=c, viscous=d,
                                                    velocity_scale=friction.velocity_scale))
    if args.backlash is not None:
        deg = _numbers(args.backlash, "--backlash", "effects.backlash", (1, 2),
                       "DEG (both joints) or DEG1,DEG2")
        widths = (deg[0], deg[0]) if len(deg) == 1 else (deg[0], deg[1])
        for i, w in enumerate(widths):
            check_range(f"effects.backlash[{i}]", w, 0.0, 10.0, "°")
        backlash = BacklashParams(width=(math.radians(widths[0]), math.radians(widths[1])))
    if args.friction is not None or args.backlash is not None:
        changes["effects"] = JointEffects(friction=friction, backlash=backlash)
    if args.delay is not None:
        n = _numbers(args.delay, "--delay", "delays", (2,), "SENSE,ACT (control periods)")
        whole: list[Any] = [int(x) if x.is_integer() else x for x in n]
        changes["delays"] = _prefixed("delays", lambda: Delays(sensing=whole[0],
                                                                 actuation=whole[1]))
    if args.force_reference is not None:
        if args.force_reference in ("none", "gait"):
            changes["force_reference"] = args.force_reference
            changes["force_table"] = None
        else:
            try:
                profile = load_force_table(args.force_reference)
            except ConfigError as err:
                raise ConfigError("force_table", f"--force-reference: {err}") from err
            changes["force_reference"] = "table"
            changes["force_table"] = tuple(
                (float(t), float(f[0]), float(f[1]))
                for t, f in zip(profile.times, profile.torques, strict=True))
    return replace(config, **changes) if changes else config


def _print_plant(summary: dict[str, Any], out: Any) -> None:
    """The plant line and the interaction torques, when the plant is not the default."""
    plant = summary["plant"]
    if plant["kind"] == "rigid" and plant["user"] == "none" and not plant["friction"] \
            and not any(plant["delays"].values()):
        return
    kinds = sorted({leg["plant_kind"] for leg in summary["legs"].values()})
    out.write(f"\nplant: {', '.join(kinds)}; measure {plant['measure']}; delays "
              f"{plant['delays']['sensing']}/{plant['delays']['actuation']} periods "
              f"(sensing/actuation); force reference {plant['force_reference']}\n")
    inter = summary["metrics"].get("interaction")
    if inter is None:
        return
    out.write(f"{'joint':<12}{'|F| peak N·m':>14}{'F rms N·m':>12}\n")
    for name, j in inter["joints"].items():
        out.write(f"{name:<12}{j['peak']:>14.3f}{j['rms']:>12.3f}\n")


def _check_writable(path: str) -> None:
    """Refuse an unwritable destination before running, not after."""
    folder = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(folder) or not os.access(folder, os.W_OK):
        raise ConfigError("save", f"--save: cannot write into {folder!r}")


def cmd_simulate(args: argparse.Namespace) -> int:
    config = _plant_options(args, _session_config(args))
    if args.save is not None:
        _check_writable(args.save)
    result = run_session(config)
    summary = result.summary()
    if args.save is not None:
        save_samples(result, args.save)
    if args.json:
        json.dump(summary, sys.stdout, indent=2, default=_json_default)
        sys.stdout.write("\n")
    else:
        _print_table(summary, sys.stdout)
        _print_plant(summary, sys.stdout)
    return 0


def _json_default(obj: Any) -> Any:
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, (np.floating, np.integer)):
        return obj.item()
    raise TypeError(f"not JSON serialisable: {type(obj).__name__}")


#: The session each controller is benchmarked on (the routine its paper uses).
#: The routine each controller is benchmarked on: THOSMC on paper 000's knee–ankle routine,
#: every other catalogue controller (built-in or plug-in) on paper 001's gait.
BENCH_ROUTINE = {"thosmc": "acl"}


def bench_cases() -> tuple[tuple[str, str], ...]:
    return tuple((name, BENCH_ROUTINE.get(name, "gait")) for name in default_catalogue().names)


def bench_sim(duration: float, runs: int) -> dict[str, Any]:
    from server.bench_stages import stage_breakdown

    """Real-time factor of whole simulated sessions, per controller (median of ``runs``)."""
    cases = []
    for controller, routine in bench_cases():
        fields: dict[str, Any] = {"routine": routine, "controller": controller,
                                  "duration": duration, "lead_in": 0.0, "lead_out": 0.0}
        config = SessionConfig(**fields)
        plan = build_session(config)
        run_session(plan)  # warm-up: loads (or compiles) the kernels
        times, metric_times = [], []
        for _ in range(runs):
            t0 = time.perf_counter()
            simulate_plan(plan)
            t1 = time.perf_counter()
            run_session(plan)
            t2 = time.perf_counter()
            times.append(t1 - t0)
            metric_times.append((t2 - t1) - (t1 - t0))
        simulated = plan.duration
        rtf = [simulated / t for t in times]
        cases.append({
            "controller": controller, "routine": routine, "rate_hz": 1.0 / config.dt,
            "simulated_s": simulated, "runs": runs,
            "wall_s_median": statistics.median(times),
            "real_time_factor_median": statistics.median(rtf),
            "real_time_factor_min": min(rtf), "real_time_factor_max": max(rtf),
            "metrics_s_median": statistics.median(metric_times),
            # Per stage of one leg (server/bench_stages.py): reference, controller, sensor and
            # observer, plant, recording; reference_numpy_s is the path the compiled
            # reference replaced, timed in the same run.
            "stages": stage_breakdown(plan, runs),
        })
    return {
        "benchmark": "sim",
        "what": "simulated seconds per wall second of whole simulated sessions: reference "
                "generation, controller, sensor model, RK4 plant, saturation and the "
                "recording of every sample, at 1 kHz on one core; metrics_s_median is the "
                "extra time the metrics take afterwards; stages: seconds per stage of one "
                "leg (reference, controller, sensor and observer, plant, recording)",
        "cases": cases,
    }


def cmd_bench(args: argparse.Namespace) -> int:
    if args.which == "loop":
        from server.bench_runtime import bench_loop

        duration = 60.0 if args.duration is None else args.duration
        check_range("--duration", duration, 1.0, 3600.0, "s")
        report = bench_loop(duration, load=not args.no_load)
        text = (f"loop lateness p50 {report['lateness_us']['p50']:.1f} µs, p99 "
                f"{report['lateness_us']['p99']:.1f} µs, p99.9 "
                f"{report['lateness_us']['p99_9']:.1f} µs, max "
                f"{report['lateness_us']['max']:.0f} µs; missed deadlines "
                f"{report['missed_deadlines']} of {report['periods']}\n")
    elif args.which == "estop":
        from server.bench_runtime import bench_estop

        check_range("--trials", args.trials, 1, 10000)
        report = bench_estop(args.trials)
        h = report["periods_to_hold"]
        text = (f"e-stop to hold torque: median {h['median']} periods, max {h['max']} "
                f"({report['trials']} trials)\n")
    else:
        duration = 60.0 if args.duration is None else args.duration
        report = bench_sim(duration, args.runs)
        text = "".join(f"{c['controller']:<8}{c['routine']:<6} real-time factor "
                       f"{c['real_time_factor_median']:8.0f}× (median of {c['runs']})\n"
                       for c in report["cases"])
    if args.json:
        json.dump(report, sys.stdout, indent=2)
        sys.stdout.write("\n")
    else:
        sys.stdout.write(text)
    return 0


def _fault_option(text: str) -> Any:
    from exocore.bridges.simulated import FaultInjection

    kind, _, rest = text.partition("@")
    if not rest:
        raise ConfigError("--fault", f"--fault {text!r}: write KIND@T[:MAG[:JOINT]]")
    parts = rest.split(":")
    try:
        values = [float(x) for x in parts]
    except ValueError:
        raise ConfigError("--fault", f"--fault {text!r}: T, MAG and JOINT are numbers") from None
    start = values[0]
    magnitude = values[1] if len(values) > 1 else {"slow_replies": 0.002,
                                                    "stalled_loop": 0.2,
                                                    "spasm": 25.0}.get(kind, 0.0)
    joint = int(values[2]) if len(values) > 2 else 0
    duration = 1.0 if kind == "spasm" else math.inf
    return FaultInjection(kind, start, duration, magnitude, joint)


def cmd_run(args: argparse.Namespace) -> int:
    from exocore.bridges.simulated import SimulatorBridgeConfig
    from exocore.runtime.loop import LoopConfig
    from exocore.runtime.process import SessionProcess
    from exocore.runtime.session_runtime import LimitOverrides, RuntimeConfig
    from exocore.runtime.states import STATES

    check_range("--duration", args.duration, 0.5, 3600.0, "s")
    controller = args.controller or DEFAULT_CONTROLLER[args.routine]
    session = SessionConfig(routine=args.routine, controller=controller,
                            duration=args.duration)
    faults = tuple(_fault_option(f) for f in args.fault)
    cap = None
    if args.torque_cap is not None:
        try:
            values = tuple(float(x) for x in args.torque_cap.split(","))
        except ValueError:
            raise ConfigError("--torque-cap", "--torque-cap takes two numbers [N·m]") from None
        if len(values) != 2:
            raise ConfigError("--torque-cap", "--torque-cap takes one value per joint (2)")
        cap = (values[0], values[1])
    cfg = RuntimeConfig(session=session, pace=args.pace,
                        simulator=SimulatorBridgeConfig(faults=faults),
                        limits=LimitOverrides(torque_cap=cap),
                        loop=LoopConfig(pace=args.pace, exit_when_latched=True))
    if args.save is not None:
        _check_writable(args.save)
    chunks: list[np.ndarray] = []
    with SessionProcess(cfg) as sp:
        sp.start()
        sp.send("start")
        if args.estop_at is not None:
            t_end = time.monotonic() + args.estop_at
            while time.monotonic() < t_end and sp.alive():
                sp.heartbeat()
                chunks.append(sp.drain())
                time.sleep(0.01)
            sp.send("estop")
        result = sp.wait(timeout=args.duration * 3 + 120.0, on_samples=chunks.append)
        code, flight = sp.flight.read()
    samples: Any = np.concatenate(chunks) if chunks else np.empty(0)
    states = [STATES[int(c)].value for c in samples["state"]] if samples.size else []
    sequence = [s for i, s in enumerate(states) if i == 0 or s != states[i - 1]]
    lat = samples["lateness"] * 1e6 if samples.size else np.zeros(1)
    p99_9 = float(np.percentile(lat, 99.9))
    report: dict[str, Any] = {
        "config": cfg.to_dict(), "outcome": result, "states": sequence,
        "samples": int(samples.size), "flight_recorder": {"fault": code, "samples": flight.size},
        "lateness_us": {"p50": float(np.percentile(lat, 50)),
                        "p99_9": p99_9, "max": float(lat.max())},
    }
    if args.save is not None:
        np.savez_compressed(args.save, samples=samples, flight=flight,
                            report=np.array(json.dumps(report)))
    if args.json:
        json.dump(report, sys.stdout, indent=2)
        sys.stdout.write("\n")
    else:
        out = result or {}
        sys.stdout.write(f"states: {' → '.join(sequence)}\n"
                         f"ended {out.get('state')} (fault: {out.get('fault')}"
                         f"{'; ' + out['message'] if out.get('message') else ''}), "
                         f"{samples.size} samples recorded, lateness p99.9 "
                         f"{p99_9:.0f} µs\n")
    return 0


def cmd_faults(args: argparse.Namespace) -> int:
    from exocore.runtime.campaign import DEFAULT_FAULTS, run_campaign

    check_range("--duration", args.duration, 2.0, 600.0, "s")
    faults = tuple(_fault_option(f) for f in args.fault) or DEFAULT_FAULTS
    session = SessionConfig(duration=args.duration, lead_in=2.0, lead_out=2.0)
    rows = run_campaign(faults, session)
    if args.json:
        json.dump({"campaign": "simulator bridge, fast pace, ACL routine", "rows": rows},
                  sys.stdout, indent=2)
        sys.stdout.write("\n")
        return 0

    def seconds(x: float | None) -> str:
        return "-" if x is None else f"{x:.3f} s"

    sys.stdout.write(f"{'fault':<22}{'end state':<11}{'latched':<16}{'detected':>10}  "
                     f"{'stop cat.':<10}{'torque off':>11}  samples before onset\n")
    for r in rows:
        f = r["fault"]
        name = f["kind"] + (f" {f['magnitude']:g}" if f["magnitude"] else "")
        sys.stdout.write(f"{name:<22}{r['state']:<11}{r['latched']:<16}"
                         f"{seconds(r['detected_after_s']):>10}  {r['stop_category']:<10}"
                         f"{seconds(r['torque_off_after_s']):>11}  "
                         f"{'all' if r['samples_before_onset_complete'] else 'GAPS'}\n")
    return 0


def cmd_controllers(args: argparse.Namespace) -> int:
    from exocore.lab.report_card import default_choices

    # "_defaults" cannot be a controller's name (names start with a letter).
    json.dump({**controller_catalogue(), "_defaults": default_choices()}, sys.stdout, indent=2)
    sys.stdout.write("\n")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="exoconsole", description=__doc__.split("\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)

    sim = sub.add_parser("simulate", help="run a simulated session and print its metrics")
    sim.add_argument("--routine", choices=ROUTINES, default="acl")
    sim.add_argument("--controller", choices=default_catalogue().names, default=None,
                     help=f"default: {DEFAULT_CONTROLLER['acl']} for acl, "
                        f"{DEFAULT_CONTROLLER['gait']} for gait (the report card's choice)")
    group = sim.add_mutually_exclusive_group()
    group.add_argument("--duration", type=float, default=None, help="routine duration [s]")
    group.add_argument("--repetitions", type=int, default=None, help="routine cycles")
    sim.add_argument("--seed", type=int, default=0)
    sim.add_argument("--uncertainty", type=float, default=None,
                     help="nominal-model error fraction (default 0.2; paper ACL 0)")
    sim.add_argument("--disturbance", choices=("none", "paper", "spasm"), default=None)
    sim.add_argument("--disturbance-csv", default=None, metavar="FILE",
                     help="user-defined d(t): CSV rows t_s,d1_Nm,d2_Nm, t from the session start "
                          "(linear in between, 0 outside)")
    sim.add_argument("--save", default=None, metavar="FILE.npz",
                     help="write every recorded sample (SI) and the summary to an .npz file")
    sim.add_argument("--paper-conditions", action="store_true",
                     help="the paper's own numerical experiment (plant, gains, q(0), protocol)")
    sim.add_argument("--legs", choices=("left", "right", "both"), default="right")
    sim.add_argument("--gain", action="append", default=[], metavar="NAME=VALUE[,VALUE]",
                     help="override a controller gain (see `exoconsole controllers`)")
    sim.add_argument("--cycle-duration", type=float, default=None,
                     help="ACL cycle / gait period [s]")
    sim.add_argument("--amplitude", type=float, default=None, help="gait amplitude A")
    sim.add_argument("--window-start", type=float, default=None,
                     help="start the metrics window here [s]")
    sim.add_argument("--substeps", type=int, default=None, help="RK4 steps per control period")
    sim.add_argument("--sensors", choices=tuple(SENSOR_PRESETS), default=None,
                     help="sensor model (default: encoder; paper conditions: ideal)")
    sim.add_argument("--plant", choices=PLANTS, default=None,
                     help="rigid joints (default) or series elastic actuators (paper 001 §6.2)")
    sim.add_argument("--measure", choices=("link", "motor"), default=None,
                     help="encoders the controller reads: link (default) or motor (SEA only)")
    sim.add_argument("--user", choices=USERS, default=None,
                     help="a virtual user strapped to the exoskeleton (default: none)")
    sim.add_argument("--user-stiffness", default=None, metavar="K1,K2",
                     help="resisting / intending user's joint stiffness [N·m/rad]")
    sim.add_argument("--user-damping", default=None, metavar="D1,D2",
                     help="resisting / intending user's joint damping [N·m·s/rad]")
    sim.add_argument("--user-support", default=None, metavar="S",
                     help="share of its own limb weight the user carries, 0–1 (default 1)")
    sim.add_argument("--intention-phase", default=None, metavar="RAD",
                     help="lead of the intending user's motion over the routine [rad of cycle]")
    sim.add_argument("--intention-amplitude", default=None, metavar="SCALE",
                     help="intended excursion relative to the routine's (default 1)")
    sim.add_argument("--friction", default=None, metavar="COULOMB,VISCOUS",
                     help="joint friction [N·m, N·m·s/rad], both joints (or C1,C2,V1,V2)")
    sim.add_argument("--backlash", default=None, metavar="DEG",
                     help="gear backlash, full width [°] (needs --plant sea)")
    sim.add_argument("--delay", default=None, metavar="SENSE,ACT",
                     help="sensing and actuation delays [control periods]")
    sim.add_argument("--force-reference", default=None, metavar="gait|FILE.csv",
                     help="interaction-torque reference for the hybrid controller: the gait "
                          "profile, or a CSV t_s,F1_Nm,F2_Nm (t from the session start)")
    sim.add_argument("--json", action="store_true", help="print the full JSON document")
    sim.set_defaults(func=cmd_simulate)

    bench = sub.add_parser("bench", help="benchmarks (figures explained in the README)")
    bench.add_argument("which", nargs="?", choices=("sim", "loop", "estop"), default="sim",
                       help="sim: simulator speed; loop: real-time loop lateness under load; "
                            "estop: periods from an e-stop to the hold torque")
    bench.add_argument("--duration", type=float, default=None,
                       help="sim: simulated seconds per run; loop: seconds of real time "
                            "(default 60 for both)")
    bench.add_argument("--runs", type=int, default=5, help="sim: runs per controller")
    bench.add_argument("--trials", type=int, default=100, help="estop: e-stops")
    bench.add_argument("--no-load", action="store_true",
                       help="loop: no second process loading the other core")
    bench.add_argument("--json", action="store_true")
    bench.set_defaults(func=cmd_bench)

    ctl = sub.add_parser("controllers", help="controllers, their gains, defaults and ranges")
    ctl.set_defaults(func=cmd_controllers)

    run = sub.add_parser("run", help="run a session through the real-time runtime (its own "
                                     "process, supervisor, simulator bridge) and report it")
    run.add_argument("--routine", choices=ROUTINES, default="acl")
    run.add_argument("--controller", choices=default_catalogue().names, default=None)
    run.add_argument("--duration", type=float, default=10.0, help="routine duration [s]")
    run.add_argument("--pace", choices=("realtime", "fast"), default="realtime")
    run.add_argument("--fault", action="append", default=[], metavar="KIND@T[:MAG[:JOINT]]",
                     help="inject a simulator fault at session time T [s]: "
                          "encoder_freeze, nan, dropped_link, slow_replies, spasm, "
                          "stalled_loop, estop_button (MAG: s or N·m)")
    run.add_argument("--estop-at", type=float, default=None, metavar="T",
                     help="send the e-stop command T seconds after start")
    run.add_argument("--torque-cap", default=None, metavar="T1,T2",
                     help="per-patient torque cap per joint [N·m]")
    run.add_argument("--save", default=None, metavar="FILE.npz", help="every recorded sample")
    run.add_argument("--json", action="store_true")
    run.set_defaults(func=cmd_run)

    faults = sub.add_parser("faults", help="fault campaign: inject each simulator fault into a "
                                           "session and report how it ended")
    faults.add_argument("--fault", action="append", default=[], metavar="KIND@T[:MAG[:JOINT]]",
                        help="faults to inject, one session each (default: every kind at 8 s)")
    faults.add_argument("--duration", type=float, default=12.0, help="routine duration [s]")
    faults.add_argument("--json", action="store_true")
    faults.set_defaults(func=cmd_faults)

    add_reproduce_parser(sub)
    cli_sweep.add_parser(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    args = build_parser().parse_args(argv)
    try:
        code: int = args.func(args)
    except ConfigError as exc:
        sys.stderr.write(f"exoconsole: invalid configuration: {exc}\n")
        return 2
    except ValueError as exc:
        sys.stderr.write(f"exoconsole: invalid input: {exc}\n")
        return 2
    except OSError as exc:
        sys.stderr.write(f"exoconsole: {exc}\n")
        return 2
    return code


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())


__all__ = ["build_parser", "main"]
