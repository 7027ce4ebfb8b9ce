"""``exoconsole bench crash``: what a ``kill -9`` of the server costs a running session.

Each trial starts ``exoconsole serve`` in its own process (loopback port, fresh data
folder) and, through the REST API, two real-time simulated sessions that get the client's
heartbeat as the console page sends it: A, whose simulated bridge stalls one read (60 ms,
past its 30 ms stall limit and short of the watchdog's 100 ms) so that it faults and waits,
latched, for an acknowledgement; and B, which runs its routine. Once A has faulted the
server is SIGKILLed at a random moment (seeded) of B's routine, so the kill falls anywhere
in the recorder's flush cycle. Measured per trial:

* ``noticed_s`` — from the SIGKILL to the moment B's loop saw its host gone (its command
  pipe's end-of-file; the loop's clock is CLOCK_MONOTONIC, as this process's
  ``time.perf_counter``);
* ``torque_off_s`` — from the SIGKILL to B's torque off: its category-1 stop (brake and
  hold until still, then the hold torque ramps down over ``release_time``);
* ``loop_exit_s`` — from the SIGKILL to B's loop process gone;
* ``lost_s`` — per session (A and B), the session time of the period in which the loop saw
  its host gone minus that of the newest stored sample: recorded before the server died,
  never stored. (What the loop records after that, its stop, has no one to store it.)

Both figures come from the loop's own outcome, which it logs as its last words when its host
is gone (``exocore-loop outcome: {...}``, to the server's log it inherited). The server is
then restarted on the same folder and reads back A: its fault, message and stop category as
before the kill, and B's ``ended_at`` against its last stored sample.
"""

from __future__ import annotations

import json
import os
import random
import statistics
import tempfile
import threading
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import httpx

from exocore.runtime.process import LAST_WORDS
from server.bench.server_process import ServerProcess

PASSWORD = "bench crash password"
#: [s] the recorder's bound passed to the server (EXO_FLUSH_SECONDS).
FLUSH_SECONDS = 0.25
PERIOD = 0.001  # [s] the sessions' control period
#: A's fault: one read of its simulated bridge blocks this long, past its stall limit.
STALL = {"kind": "stalled_loop", "start": 1.0, "magnitude": 0.06}
PATIENT = {"code": "CRASH-1", "sex": "female", "height_m": 1.68, "mass_kg": 64.0,
           "affected_side": "right"}


def server_env() -> dict[str, str]:
    """The crash trial's server settings: unbuffered output (the loops' last words reach the
    log as written) and the recorder's bound."""
    return {"PYTHONUNBUFFERED": "1", "EXO_FLUSH_SECONDS": str(FLUSH_SECONDS)}


def process_alive(pid: int) -> bool:
    """Whether ``pid`` runs (a zombie, gone but not reaped, does not)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[-1].split()[0] != "Z"
    except FileNotFoundError:
        return False


def last_words(log: Path) -> list[dict[str, Any]]:
    """The outcomes the loops logged when their host was gone, oldest first."""
    return [json.loads(line.split(LAST_WORDS, 1)[1]) for line in log.read_text().splitlines()
            if LAST_WORDS in line]


def watch_exits(loops: Mapping[int, int], seconds: float = 30.0) -> dict[int, float]:
    """Session id → the ``time.perf_counter`` at which its loop process (``loops``: session
    id → pid) was seen gone, polled every 2 ms for at most ``seconds``."""
    gone: dict[int, float] = {}
    deadline = time.monotonic() + seconds
    while len(gone) < len(loops) and time.monotonic() < deadline:
        for sid, pid in loops.items():
            if sid not in gone and not process_alive(pid):
                gone[sid] = time.perf_counter()
        time.sleep(0.002)
    return gone


class Heartbeats:
    """The client's heartbeat, as the console page sends it: every 0.1 s to each session in
    ``sessions``, from its own thread, from :meth:`start` until :meth:`stop` or the server
    is gone."""

    def __init__(self, url: str) -> None:
        self.url = url
        self.sessions: list[int] = []
        self._stopped = threading.Event()
        self._thread: threading.Thread | None = None

    def start(self, headers: Mapping[str, str]) -> None:
        self._thread = threading.Thread(target=self._beat, args=(dict(headers),), daemon=True)
        self._thread.start()

    def _beat(self, headers: dict[str, str]) -> None:
        with httpx.Client(base_url=self.url, headers=headers, timeout=5) as hb:
            while not self._stopped.is_set():
                for sid in list(self.sessions):
                    try:
                        hb.post(f"/api/v1/sessions/{sid}/heartbeat")
                    except httpx.HTTPError:
                        return  # the server is gone
                self._stopped.wait(0.1)

    def stop(self) -> None:
        self._stopped.set()

    def join(self, timeout: float) -> None:
        if self._thread is not None:
            self._thread.join(timeout)


def kill_server(server: ServerProcess, heartbeats: Heartbeats, loops: Mapping[int, int]
                ) -> tuple[float, dict[int, float]]:
    """SIGKILL ``server`` (its client's heartbeats stop with it) and watch the loops
    (``loops``: session id → pid) leave: the kill's ``time.perf_counter`` and
    :func:`watch_exits`'s."""
    killed = time.perf_counter()
    server.kill()
    heartbeats.stop()
    gone = watch_exits(loops)
    heartbeats.join(10)
    return killed, gone


def _row(api: httpx.Client, sid: int) -> dict[str, Any]:
    return dict(api.get(f"/api/v1/sessions/{sid}").raise_for_status().json())


def _wait(api: httpx.Client, sid: int, ok: Any, seconds: float) -> dict[str, Any]:
    deadline = time.monotonic() + seconds
    while True:
        row = _row(api, sid)
        if ok(row) or time.monotonic() > deadline:
            return row
        time.sleep(0.05)


def _trial(folder: Path, rng: random.Random) -> dict[str, Any]:
    data, log = folder / "data", folder / "server.log"
    server = ServerProcess(data, log, env=server_env(), append=True)
    heartbeats = Heartbeats(server.url)
    try:
        token = server.first_admin_token("bench", PASSWORD, clinic="Bench", token_name="bench")
        auth = {"Authorization": f"Bearer {token}"}
        api = httpx.Client(base_url=server.url, headers=auth, timeout=60)
        pid = api.post("/api/v1/patients", json=PATIENT).raise_for_status().json()["id"]
        heartbeats.start(auth)
        body = {"patient_id": pid, "routine": "acl", "pace": "realtime", "duration_s": 60.0}
        a = api.post("/api/v1/sessions", json={
            **body, "limits": {"stall_time": 0.03},
            "simulator": {"faults": [STALL]}}).raise_for_status().json()
        heartbeats.sessions.append(a["id"])
        b = api.post("/api/v1/sessions", json=body).raise_for_status().json()
        heartbeats.sessions.append(b["id"])
        _wait(api, a["id"], lambda r: r["status"] == "faulted", 20)
        before = _wait(api, a["id"], lambda r: r["stop_category"] is not None, 5)
        _wait(api, b["id"], lambda r: r["status"] == "running", 20)
        time.sleep(rng.uniform(0.3, 1.3))  # anywhere in the flush cycle
        b_state = _row(api, b["id"])["status"]
        loops = {a["id"]: a["live"]["loop_pid"], b["id"]: b["live"]["loop_pid"]}
        killed, gone = kill_server(server, heartbeats, loops)
        api.close()
    finally:
        heartbeats.stop()
        if server.proc.poll() is None:
            server.kill()
    words = last_words(log)
    restarted = ServerProcess(data, log, env=server_env(), append=True)
    try:
        with httpx.Client(base_url=restarted.url, headers=auth, timeout=60) as api:
            after = {sid: _row(api, sid) for sid in loops}
            stored = {sid: next(iter(api.get(f"/api/v1/sessions/{sid}/samples",
                                             params={"channels": "t,wall"}
                                             ).raise_for_status().json()["legs"].values()))
                      for sid in loops}
    finally:
        restarted.stop()
    offset = time.time() - time.perf_counter()
    by_fault = {w["fault"]: w for w in words}
    wa, wb = by_fault.get("stall"), by_fault.get("host_lost")
    if wa is None or wb is None or wa["host_lost_at"]["period"] is None \
            or wb["host_lost_at"]["period"] is None:
        # A loop that ended before the kill (on a shared machine, a stall long enough for
        # the watchdog to end it) measures nothing: the trial is void, and says why.
        return {"void": "a loop ended before the server was killed, or A never faulted",
                "last_words": words}

    def lost(sid: int, w: dict[str, Any]) -> float:
        return float(w["host_lost_at"]["period"] * PERIOD - stored[sid]["t"][-1])

    kept = {k: after[a["id"]][k] for k in ("fault", "fault_message", "stop_category")}
    return {
        "b_state_at_kill": b_state,
        "noticed_s": wb["host_lost_at"]["clock"] - killed,
        "a_noticed_s": wa["host_lost_at"]["clock"] - killed,
        "torque_off_s": wb["torque_off_at"]["clock"] - killed,
        "loop_exit_s": gone.get(b["id"], float("nan")) - killed,
        "b_stop_phases": wb["stop_phases"],
        "lost_s": {"a": lost(a["id"], wa), "b": lost(b["id"], wb)},
        "ended_at_minus_last_sample_s": after[b["id"]]["ended_at"]
        - (offset + stored[b["id"]]["wall"][-1]),
        "a_before_kill": {k: before[k] for k in kept},
        "a_after_restart": {"status": after[a["id"]]["status"], **kept},
        "a_kept": kept == {k: before[k] for k in kept} and kept["fault"] is not None,
    }


def _summary(values: list[float]) -> dict[str, float]:
    return {"median": statistics.median(values), "max": max(values), "min": min(values)}


def bench_crash(trials: int = 5, seed: int = 0) -> dict[str, Any]:
    """``trials`` crash trials (see the module docstring); medians and maxima."""
    rng = random.Random(seed)
    runs = []
    with tempfile.TemporaryDirectory(prefix="exo-bench-crash-") as tmp:
        for i in range(trials):
            runs.append(_trial(Path(tmp) / f"trial-{i}", rng))
    void = [r for r in runs if "void" in r]
    runs = [r for r in runs if "void" not in r]
    if not runs:
        raise RuntimeError(f"every trial was void: {void}")
    lost = [r["lost_s"][k] for r in runs for k in ("a", "b")]
    return {
        "trials": trials, "valid_trials": len(runs), "void_trials": void, "seed": seed,
        "flush_seconds": FLUSH_SECONDS,
        "noticed_s": _summary([r["noticed_s"] for r in runs]),
        "torque_off_s": _summary([r["torque_off_s"] for r in runs]),
        "loop_exit_s": _summary([r["loop_exit_s"] for r in runs]),
        "lost_s": _summary(lost),
        "ended_at_minus_last_sample_s": _summary(
            [abs(r["ended_at_minus_last_sample_s"]) for r in runs]),
        "faulted_session_kept": sum(r["a_kept"] for r in runs),
        "runs": runs,
        "load_average_1_5_15": list(os.getloadavg()),
    }
