"""``exoconsole bench api``: the console's server under load, measured from outside.

Starts ``exoconsole serve`` in its own process on a loopback port with a fresh data folder,
then measures

* p50/p99 latency of the main read endpoints under 20 concurrent clients (API token);
* the time to read back a whole recorded 60 s bilateral gait session at full rate (1 kHz,
  both legs: every sample of the routine, its lead-in and lead-out) to records in the
  client, in each form, interleaved: the stored Blosc2 chunks (``format=blosc2``) streamed
  and decoded as they arrive (what ``exports.fetch_records`` does for scripts) and read
  whole then decoded; the LZ4 stream (``format=lz4``, which the server transcodes from the
  stored chunks); the raw records (``format=binary``): the client's whole time (request,
  transfer, decode) and, from the ``Server-Timing`` header, the part spent in the server;
  JSON columns for comparison;
* while a 1 kHz real-time session runs: sample-to-client latency over the live WebSocket
  with 3 viewers (client receive time minus the sample's loop timestamp, both on this
  machine's monotonic clock, every sample), with the loop's lateness in that window beside
  its lateness in the same session's window without viewers.

The machine's load average is reported at the start and the end: the figures of a shared
machine say as much about its other work as about the server.

The server keeps its data in a SQLite file in its data folder, or, given ``database_url``, in
that (empty) PostgreSQL database; :func:`bench_api_both` runs the same benchmark on each, the
PostgreSQL one on a temporary cluster of its own (:mod:`server.bench.postgres_cluster`, with
``fsync`` on, as the SQLite file's ``synchronous=FULL``).
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import os
import re
import statistics
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import httpx
import numpy as np

from exocore.runtime.samples import SAMPLE_DTYPE
from server.app.services.exports import (
    fetch_records_and_response,
    read_blosc2_stream,
    read_lz4_stream,
)
from server.bench.server_process import ServerProcess
from server.storage.db import redacted_url

CLIENTS = 20
REQUESTS_PER_CLIENT = 25
PASSWORD = "bench-password-1"


def admin_token(server: ServerProcess) -> str:
    """The benchmark's first administrator on a fresh ``server``: an API token of theirs."""
    return server.first_admin_token("bench", PASSWORD, clinic="Bench", token_name="bench")


def _pct(values: list[float] | np.ndarray, q: float) -> float:
    return float(np.percentile(np.asarray(values, dtype=float), q)) if len(values) else 0.0


async def _latency(url: str, headers: dict[str, str], paths: dict[str, str]
                   ) -> dict[str, dict[str, float]]:
    out: dict[str, dict[str, float]] = {}
    async with httpx.AsyncClient(base_url=url, headers=headers, timeout=60,
                                 limits=httpx.Limits(max_connections=CLIENTS)) as client:
        for name, path in paths.items():
            times: list[float] = []

            async def one_client(p: str = path, sink: list[float] = times) -> None:
                for _ in range(REQUESTS_PER_CLIENT):
                    t0 = time.perf_counter()
                    r = await client.get(p)
                    sink.append(time.perf_counter() - t0)
                    r.raise_for_status()
            await asyncio.gather(*(one_client() for _ in range(CLIENTS)))
            out[name] = {"p50_ms": _pct(times, 50) * 1e3, "p99_ms": _pct(times, 99) * 1e3,
                         "requests": len(times)}
    return out


def _wait_end(api: httpx.Client, sid: int, timeout: float = 300) -> dict[str, Any]:
    deadline = time.monotonic() + timeout
    while True:
        s = api.get(f"/api/v1/sessions/{sid}").raise_for_status().json()
        if s["ended_at"] is not None or time.monotonic() > deadline:
            return dict(s)
        time.sleep(0.3)


def _live_latency(server: ServerProcess, api: httpx.Client, token: str, pid: int,
                  quiet: float, watched: float) -> dict[str, Any]:
    from websockets.exceptions import ConnectionClosed
    from websockets.sync.client import connect

    s = api.post("/api/v1/sessions", json={"patient_id": pid, "routine": "acl",
                                           "legs": "right", "pace": "realtime",
                                           "duration_s": quiet + watched + 20}
                 ).raise_for_status().json()
    sid = s["id"]
    stop = threading.Event()

    def beat() -> None:
        while not stop.is_set():
            api.post(f"/api/v1/sessions/{sid}/heartbeat")
            time.sleep(0.2)
    hb = threading.Thread(target=beat, daemon=True)
    hb.start()
    time.sleep(quiet)
    latencies: list[list[float]] = [[], [], []]
    window: list[float] = []

    def watch(k: int) -> None:
        url = f"ws://127.0.0.1:{server.port}/api/v1/sessions/{sid}/live"
        with connect(url, additional_headers={"Authorization": f"Bearer {token}"}) as ws:
            end = time.monotonic() + watched
            with contextlib.suppress(ConnectionClosed, TimeoutError):  # the session ended
                while time.monotonic() < end:
                    msg = json.loads(ws.recv(timeout=5))
                    now = time.monotonic()
                    if msg["type"] == "samples":
                        latencies[k].extend(now - w for w in msg["wall"])
    w0 = time.monotonic()
    viewers = [threading.Thread(target=watch, args=(k,)) for k in range(3)]
    for v in viewers:
        v.start()
    for v in viewers:
        v.join(watched + 30)
    window = [w0 + 1.0, time.monotonic()]  # from 1 s in: all three connected
    # Stop; a session that latched a fault meanwhile (a loaded machine can stall the loop)
    # waits for an acknowledgement, and a second stop ends it.
    for _ in range(3):
        api.post(f"/api/v1/sessions/{sid}/stop")
        if _wait_end(api, sid, timeout=30.0)["ended_at"] is not None:
            break
    stop.set()
    got = api.get(f"/api/v1/sessions/{sid}/samples", params={
        "channels": "wall,lateness,state"}).raise_for_status().json()["legs"]
    leg = next(iter(got.values()))
    wall, late = np.asarray(leg["wall"]), np.asarray(leg["lateness"]) * 1e6
    with_viewers = late[(wall >= window[0]) & (wall <= window[1])]
    without = late[(wall >= w0 - quiet + 1.0) & (wall < w0)]
    every = [x for v in latencies for x in v]
    final = api.get(f"/api/v1/sessions/{sid}").json()
    return {
        "session_status": final["status"], "session_fault": final["fault"],
        "viewers": 3, "samples_received": len(every),
        "sample_to_client_ms": {"p50": _pct(every, 50) * 1e3, "p99": _pct(every, 99) * 1e3,
                                "max": max(every, default=0.0) * 1e3},
        "loop_lateness_us_with_viewers": {"p50": _pct(with_viewers, 50),
                                          "p99": _pct(with_viewers, 99),
                                          "max": float(with_viewers.max(initial=0.0))},
        "loop_lateness_us_without_viewers": {"p50": _pct(without, 50),
                                             "p99": _pct(without, 99),
                                             "max": float(without.max(initial=0.0))},
    }


READBACK_SECONDS = 60.0
#: Tries of a session a loaded machine's stall may fault (each failure is reported).
ATTEMPTS = 3
READBACK_RUNS = 7


def _server_ms(r: httpx.Response) -> float:
    m = re.search(r"dur=([0-9.]+)", r.headers.get("server-timing", ""))
    return float(m.group(1)) if m else float("nan")


def _readback(api: httpx.Client, sid: int, session: dict[str, Any]) -> dict[str, Any]:
    """Read the whole recording back READBACK_RUNS times in each form, the forms
    interleaved (medians): the same moment of a shared machine for each."""
    ms: dict[str, list[float]] = {"blosc2": [], "blosc2_content": [], "lz4": [], "binary": []}
    server: dict[str, list[float]] = {k: [] for k in ms}
    counts: dict[str, int] = {}
    nbytes = dict.fromkeys(("blosc2", "lz4", "binary"), 0)
    expected = 0
    for _ in range(READBACK_RUNS):
        t0 = time.perf_counter()
        legs, r = fetch_records_and_response(api, sid)  # as scripts read it
        ms["blosc2"].append(time.perf_counter() - t0)
        server["blosc2"].append(_server_ms(r))
        nbytes["blosc2"] = int(r.headers["content-length"])
        counts = {leg: int(a.size) for leg, a in legs.items()}
        expected = sum(counts.values())
        t0 = time.perf_counter()
        r = api.get(f"/api/v1/sessions/{sid}/samples", params={"format": "blosc2"})
        legs = read_blosc2_stream(r.content, r.headers)
        ms["blosc2_content"].append(time.perf_counter() - t0)
        server["blosc2_content"].append(_server_ms(r))
        assert sum(a.size for a in legs.values()) == expected
        t0 = time.perf_counter()
        r = api.get(f"/api/v1/sessions/{sid}/samples", params={"format": "lz4"})
        legs = read_lz4_stream(r.content)
        ms["lz4"].append(time.perf_counter() - t0)
        server["lz4"].append(_server_ms(r))
        nbytes["lz4"] = len(r.content)
        assert sum(a.size for a in legs.values()) == expected
        t0 = time.perf_counter()
        r = api.get(f"/api/v1/sessions/{sid}/samples", params={"format": "binary"})
        records = np.frombuffer(r.content, dtype=SAMPLE_DTYPE.newbyteorder("<"))
        ms["binary"].append(time.perf_counter() - t0)
        server["binary"].append(_server_ms(r))
        nbytes["binary"] = len(r.content)
        assert records.size == expected
    js = []
    for _ in range(2):
        t0 = time.perf_counter()
        api.get(f"/api/v1/sessions/{sid}/samples",
                params={"channels": "t,q_deg,q_ref_deg,tau"}).raise_for_status()
        js.append(time.perf_counter() - t0)
    med = statistics.median
    figures: dict[str, Any] = {}
    for form, times in ms.items():
        figures[f"{form}_ms_median"] = med(times) * 1e3
        figures[f"{form}_ms_min"] = min(times) * 1e3
        figures[f"{form}_server_ms_median"] = med(server[form])
    return {"session_status": session["status"], "legs": sorted(counts),
            "samples_per_leg": counts, "samples": sum(counts.values()),
            "seconds_recorded_per_leg": max(counts.values(), default=0) / 1000.0,
            "bytes": nbytes, "runs": READBACK_RUNS, **figures,
            "blosc2_what": "format=blosc2 streamed (iter_raw), each chunk decoded into its "
                           "place as it arrives (exports.fetch_records): request, transfer, "
                           "decode to records",
            "blosc2_content_what": "format=blosc2, whole body (r.content) then decoded",
            "lz4_what": "format=lz4, whole body then decoded (read_lz4_stream)",
            "binary_what": "format=binary, whole body as records",
            "json_4_channels_ms_median": med(js) * 1e3,
            "target_ms": 100.0}


def bench_api(port: int | None = None, database_url: str | None = None) -> dict[str, Any]:
    """The benchmark on a fresh server: its data in a SQLite file in a temporary folder, or
    in the empty database ``database_url`` names."""
    load_start = list(os.getloadavg())
    env = None if database_url is None else {"EXO_DATABASE_URL": database_url}
    with tempfile.TemporaryDirectory() as tmp:
        data = Path(tmp) / "data"
        server = ServerProcess(data, data / "server.log", port=port, env=env)
        try:
            token = admin_token(server)
            headers = {"Authorization": f"Bearer {token}"}
            with httpx.Client(base_url=server.url, headers=headers, timeout=300) as api:
                pid = api.post("/api/v1/patients", json={
                    "code": "BENCH-1", "height_m": 1.75, "mass_kg": 75.0,
                    "affected_side": "both"}).raise_for_status().json()["id"]
                # A loaded machine can stall even a fast-paced loop (a fault ends it early):
                # only a whole recording is a read-back figure, so try again (reported).
                failed: list[dict[str, Any]] = []
                for _ in range(ATTEMPTS):
                    s = api.post("/api/v1/sessions", json={
                        "patient_id": pid, "routine": "gait", "legs": "both", "pace": "fast",
                        "duration_s": READBACK_SECONDS}).raise_for_status().json()
                    session = _wait_end(api, s["id"])
                    if session["status"] == "finished":
                        break
                    failed.append({"status": session["status"], "fault": session["fault"]})
                sid = session["id"]
                paths = {"health": "/api/v1/health", "patients": "/api/v1/patients",
                         "patient": f"/api/v1/patients/{pid}", "sessions": "/api/v1/sessions",
                         "session": f"/api/v1/sessions/{sid}",
                         "events": f"/api/v1/sessions/{sid}/events",
                         "samples_every_100": f"/api/v1/sessions/{sid}/samples?every=100"
                                              "&channels=t,q_deg",
                         "controllers": "/api/v1/controllers"}
                latency = asyncio.run(_latency(server.url, headers, paths))
                readback = {**_readback(api, sid, session), "failed_attempts": failed}
                live_failed: list[dict[str, Any]] = []
                for _ in range(ATTEMPTS):
                    live = _live_latency(server, api, token, pid, quiet=8.0, watched=8.0)
                    if live["session_status"] == "stopped" and live["samples_received"]:
                        break  # ran through both windows and was stopped by us
                    live_failed.append({"status": live["session_status"],
                                        "fault": live["session_fault"]})
                live["failed_attempts"] = live_failed
        finally:
            server.stop()
    return {"database": "sqlite" if database_url is None else redacted_url(database_url),
            "load_average_1_5_15": {"start": load_start, "end": list(os.getloadavg())},
            "cpus": os.cpu_count(),
            "clients": CLIENTS, "requests_per_client": REQUESTS_PER_CLIENT,
            "latency": latency, "readback_60s_bilateral": readback, "live_websocket": live}


def bench_api_both(port: int | None = None) -> dict[str, Any]:
    """:func:`bench_api` on a SQLite file, then on a new database of a temporary PostgreSQL
    cluster on this machine (a unix socket; ``fsync`` on), one after the other."""
    from server.bench.postgres_cluster import running_postgres

    sqlite = bench_api(port)
    with running_postgres(durable=True) as cluster:
        postgresql = bench_api(port, cluster.url(cluster.create_database()))
        postgresql["server_version"] = cluster.server_version()
    return {"sqlite": sqlite, "postgresql": postgresql}
