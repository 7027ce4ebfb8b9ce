"""A scripted session through the console's REST API (httpx), as a researcher would run one.

With an API token (create one in the console, or ``POST /api/v1/auth/tokens``):

    python examples/scripted_session.py --url http://127.0.0.1:8000 --token $EXO_TOKEN

creates a patient, previews and runs a bilateral gait session at ``pace=fast`` on the
simulator (both legs in one real-time loop), waits for it to end, and writes the metrics
(JSON), the full-rate CSV and the full-rate sample records (``.npy``) into ``--out``.

The records come as ``format=blosc2``: the stored compressed chunks, streamed, each decoded
into its place as it arrives (``server.app.services.exports.fetch_records``; the README's *Sample
formats* describes the stream for other languages). A whole 60 s bilateral session is
28 MB of records and arrives as 15 MB; ``r.content`` followed by a decode is slower (it
holds the whole body, then copies it again).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import httpx
import numpy as np

from server.app.services.exports import fetch_records


def run(url: str, token: str, out: Path, duration: float) -> dict[str, object]:
    out.mkdir(parents=True, exist_ok=True)
    with httpx.Client(base_url=url, headers={"Authorization": f"Bearer {token}"},
                      timeout=180.0) as api:
        patient = api.post("/api/v1/patients", json={
            "code": f"SCRIPT-{time.time_ns() % 10**9}", "sex": "female", "height_m": 1.70,
            "mass_kg": 65.0, "affected_side": "both", "thigh_m": 0.40, "shank_m": 0.45,
            "gait_amplitude": 0.5}).raise_for_status().json()
        body = {"patient_id": patient["id"], "routine": "gait", "legs": "both",
                "device": "sim", "pace": "fast", "duration_s": duration}
        preview = api.post("/api/v1/sessions/preview", json=body).raise_for_status().json()
        print(f"preview: {'passed' if preview['passed'] else 'FAILED'}; "
              f"{preview['bilateral_note'] or 'bilateral'}")
        for name, j in preview["joints"].items():
            print(f"  {name:<12} peak {j['peak_torque_nm']:6.2f} of {j['patient_cap_nm']:.1f}"
                  f" N·m, ROM use {100 * j['rom_use']:3.0f} %, tracking RMS "
                  f"{j['tracking_rms_deg']:.2f}°")
        session = api.post("/api/v1/sessions", json=body).raise_for_status().json()
        sid = session["id"]
        while session["ended_at"] is None:
            time.sleep(0.5)
            session = api.get(f"/api/v1/sessions/{sid}").raise_for_status().json()
        print(f"session {sid}: {session['status']}"
              f"{' (' + session['fault_message'] + ')' if session['fault_message'] else ''}")
        (out / f"session-{sid}-metrics.json").write_text(
            json.dumps(session["metrics"], indent=2))
        csv = api.get(f"/api/v1/sessions/{sid}/export/csv").raise_for_status()
        (out / f"session-{sid}.csv").write_bytes(csv.content)
        legs = fetch_records(api, sid)  # {"left": records, "right": records}
        for leg, records in legs.items():
            np.save(out / f"session-{sid}-{leg}.npy", records)
        print(f"wrote {out / f'session-{sid}.csv'} ({csv.text.count(chr(10)) - 1} samples), "
              f"the records of {', '.join(legs)} and the metrics")
        return session


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--url", default="http://127.0.0.1:8000")
    ap.add_argument("--token", default=os.environ.get("EXO_TOKEN"),
                    help="API token (default: $EXO_TOKEN)")
    ap.add_argument("--out", type=Path, default=Path("scripted-session"))
    ap.add_argument("--duration", type=float, default=12.0, help="routine duration [s]")
    args = ap.parse_args()
    if not args.token:
        sys.stderr.write("scripted_session: give --token or set EXO_TOKEN\n")
        return 2
    run(args.url, args.token, args.out, args.duration)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
