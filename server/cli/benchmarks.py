"""``exoconsole bench``: the benchmarks (targets and figures in docs/benchmarks.md)."""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from exocore.catalogue import default_catalogue
from exocore.service import bench_sim
from exocore.validation import check_range


def cmd_bench(args: argparse.Namespace) -> int:
    if args.which == "loop":
        from server.bench.runtime import bench_loop

        duration = 60.0 if args.duration is None else args.duration
        check_range("--duration", duration, 1.0, 3600.0, "s")
        report = bench_loop(duration, load=not args.no_load, legs=args.legs)
        text = (f"loop lateness p50 {report['lateness_us']['p50']:.1f} µs, p99 "
                f"{report['lateness_us']['p99']:.1f} µs, p99.9 "
                f"{report['lateness_us']['p99_9']:.1f} µs, max "
                f"{report['lateness_us']['max']:.0f} µs; missed deadlines "
                f"{report['missed_deadlines']} of {report['periods']}; skipped periods "
                f"{report['skipped_periods']} ({report['legs']} leg(s)); compute p50 "
                f"{report['compute_us']['p50']:.1f} µs (Python path "
                f"{report['compute_us_python']['p50']:.1f} µs, "
                f"×{report['compute_p50_ratio']:.1f})\n")
    elif args.which == "estop":
        from server.bench.runtime import bench_estop

        trials = 100 if args.trials is None else args.trials
        check_range("--trials", trials, 1, 10000)
        report = bench_estop(trials, legs=args.legs)
        h = report["periods_to_hold"]
        text = (f"e-stop to hold torque: median {h['median']} periods, max {h['max']} "
                f"({report['trials']} trials)\n")
    elif args.which == "api":
        from server.bench.api import bench_api, bench_api_both

        if args.both and args.database_url is not None:
            sys.stderr.write("exoconsole bench: --both starts its own PostgreSQL server; "
                             "give it or --database-url, not both\n")
            return 2
        if args.database_url is not None:
            from server.storage.db import database_location

            try:
                database_location(args.database_url)
            except ValueError as exc:
                sys.stderr.write(f"exoconsole bench: --database-url: {exc}\n")
                return 2
        if args.both:
            report = bench_api_both()
            text = _api_side_by_side(report["sqlite"], report["postgresql"])
        else:
            report = bench_api(database_url=args.database_url)
            text = _api_text(report)
    elif args.which == "crash":
        from server.bench.crash import bench_crash

        trials = 5 if args.trials is None else args.trials
        check_range("--trials", trials, 1, 100)
        report = bench_crash(trials)
        n, t, lost = report["noticed_s"], report["torque_off_s"], report["lost_s"]
        text = (f"kill -9 of the server, {report['valid_trials']} of {trials} trials "
                f"valid: the loop saw its host gone after "
                f"median {n['median'] * 1e3:.1f} ms (max {n['max'] * 1e3:.1f}); torque off "
                f"after {t['median']:.2f} s (max {t['max']:.2f}); samples lost median "
                f"{lost['median'] * 1e3:.0f} ms, max {lost['max'] * 1e3:.0f} ms (flush "
                f"{report['flush_seconds']} s); the faulted session's fault kept in "
                f"{report['faulted_session_kept']} of {report['valid_trials']}\n")
    elif args.which == "live":
        from server.bench.live import bench_live

        watched = 20.0 if args.duration is None else args.duration
        check_range("--duration", watched, 5.0, 600.0, "s")
        report = bench_live(watched=watched)
        b, v = report["browser"], report["view3d"]
        lw, lq = report["loop_lateness_us_with_viewers"], report["loop_lateness_us_without_viewers"]
        text = (f"browser: {b['chart_paints_per_s']:.1f} chart paints/s, sample-to-paint p50 "
                f"{b['sample_to_paint_ms']['p50']:.0f} ms p99 {b['sample_to_paint_ms']['p99']:.0f}"
                f" ms; 3D view {v['pose_updates_per_s']:.1f} pose updates/s\n"
                f"loop lateness p99 {lw['p99']:.0f} µs (max {lw['max']:.0f}) with viewers, "
                f"{lq['p99']:.0f} µs (max {lq['max']:.0f}) without\n")
        e = report.get("estop") or {}
        if e.get("press_to_sent_frame_ms"):
            sent, seen = e["press_to_sent_frame_ms"], e["press_to_confirmed_frame_ms"]
            text += (f"E-STOP on the page ({e['trials']} presses): press to the frame showing it "
                     f"sent p50 {sent['p50']:.0f} ms p99 {sent['p99']:.0f} ms; to the frame "
                     f"showing it confirmed p50 {seen['p50']:.0f} ms p99 {seen['p99']:.0f} ms\n")
            ans, on_page = e["press_to_loop_answer_ms"], e["press_to_answer_on_page_ms"]
            text += (f"  of which press to the loop's answer p50 {ans['p50']:.0f} ms p99 "
                     f"{ans['p99']:.0f} ms, to the page's thread having it p50 "
                     f"{on_page['p50']:.0f} ms p99 {on_page['p99']:.0f} ms\n")
    else:
        duration = 60.0 if args.duration is None else args.duration
        check_range("--duration", duration, 0.5, 3600.0, "s")
        check_range("--runs", args.runs, 1, 1000)
        from server.bench.stages import stage_breakdown

        report = bench_sim(duration, args.runs, default_catalogue(), stages=stage_breakdown)
        text = "".join(f"{c['controller']:<8}{c['routine']:<6} real-time factor "
                       f"{c['real_time_factor_median']:8.0f}× (median of {c['runs']})\n"
                       for c in report["cases"])
    if args.json:
        json.dump(report, sys.stdout, indent=2)
        sys.stdout.write("\n")
    else:
        sys.stdout.write(text)
    return 0


def _api_text(report: dict[str, Any]) -> str:
    ws = report["live_websocket"]["sample_to_client_ms"]
    text = "".join(f"{name:<12} p50 {v['p50_ms']:6.1f} ms  p99 {v['p99_ms']:6.1f} ms\n"
                   for name, v in report["latency"].items())
    rb = report["readback_60s_bilateral"]
    return text + (f"60 s bilateral readback ({rb['samples']} samples) "
                   f"{rb['blosc2_ms_median']:.0f} ms blosc2 "
                   f"({rb['blosc2_server_ms_median']:.0f} ms in the server), "
                   f"{rb['lz4_ms_median']:.0f} ms lz4, {rb['binary_ms_median']:.0f} ms "
                   f"binary; live WebSocket p99 {ws['p99']:.1f} ms with 3 viewers; database "
                   f"{report['database']}; load average "
                   f"{report['load_average_1_5_15']['start'][0]:.1f}\n")


#: The read-back figures ``bench api --both`` sets side by side: (label, key).
_READBACK_ROWS = (("readback blosc2", "blosc2"), ("  in the server", "blosc2_server"),
                  ("readback lz4", "lz4"), ("readback binary", "binary"),
                  ("  in the server", "binary_server"))


def _api_side_by_side(sqlite: dict[str, Any], postgresql: dict[str, Any]) -> str:
    """The SQLite and PostgreSQL runs of ``bench api``, one figure a line [ms]."""
    out = [f"{'[ms]':<20}{'SQLite p50':>11}{'p99':>8}{'PostgreSQL p50':>16}{'p99':>8}"]
    for name, s in sqlite["latency"].items():
        p = postgresql["latency"][name]
        out.append(f"{name:<20}{s['p50_ms']:11.1f}{s['p99_ms']:8.1f}"
                   f"{p['p50_ms']:16.1f}{p['p99_ms']:8.1f}")
    out.append(f"{'60 s bilateral':<20}{'SQLite median':>19}{'PostgreSQL median':>24}")
    srb, prb = sqlite["readback_60s_bilateral"], postgresql["readback_60s_bilateral"]
    for label, key in _READBACK_ROWS:
        out.append(f"{label:<20}{srb[f'{key}_ms_median']:19.1f}"
                   f"{prb[f'{key}_ms_median']:24.1f}")
    sws = sqlite["live_websocket"]["sample_to_client_ms"]
    pws = postgresql["live_websocket"]["sample_to_client_ms"]
    out.append(f"{'live WebSocket p99':<20}{sws['p99']:19.1f}{pws['p99']:24.1f}")
    out.append(f"PostgreSQL {postgresql.get('server_version', '')} (temporary cluster, unix "
               f"socket, fsync on); load average "
               f"{sqlite['load_average_1_5_15']['start'][0]:.1f} at the start, "
               f"{postgresql['load_average_1_5_15']['end'][0]:.1f} at the end")
    return "\n".join(out) + "\n"


def add_parser(sub: Any) -> None:
    """The ``bench`` subcommand."""
    bench = sub.add_parser("bench", help="benchmarks (targets and figures in docs/benchmarks.md)")
    bench.add_argument("which", nargs="?",
                       choices=("sim", "loop", "estop", "api", "live", "crash"),
                       default="sim",
                       help="sim: simulator speed; loop: real-time loop lateness under load; "
                            "estop: periods from an e-stop to the hold torque; api: the "
                            "server's latency, readback and live WebSocket; live: the "
                            "browser console watching a real-time session; crash: kill -9 "
                            "of the server mid-session (samples lost, torque-off time, a "
                            "faulted session's record after the restart)")
    bench.add_argument("--duration", type=float, default=None,
                       help="sim: simulated seconds per run; loop: seconds of real time "
                            "(default 60 for both); live: seconds watched (default 20)")
    bench.add_argument("--runs", type=int, default=5, help="sim: runs per controller")
    bench.add_argument("--trials", type=int, default=None,
                       help="estop: e-stops (default 100); crash: server kills (default 5)")
    bench.add_argument("--legs", choices=("one", "both"), default="one",
                       help="loop, estop: one leg or a bilateral session (both legs)")
    bench.add_argument("--no-load", action="store_true",
                       help="loop: no second process loading the other core")
    bench.add_argument("--database-url", default=None, metavar="URL",
                       help="api: the server's database, an empty PostgreSQL one "
                            "(postgresql://…) or a new SQLite file (sqlite:///PATH) "
                            "(default: a SQLite file in a temporary folder)")
    bench.add_argument("--both", action="store_true",
                       help="api: run on a SQLite file, then on a temporary PostgreSQL "
                            "server of its own (initdb, fsync on), and set the figures side "
                            "by side")
    bench.add_argument("--json", action="store_true")
    bench.set_defaults(func=cmd_bench)
