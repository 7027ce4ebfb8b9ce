"""The exoconsole command line, as a user runs it."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from exocore.catalogue import default_catalogue
from server.cli.main import main

METRIC_FIELDS = {"mae", "rmse", "std", "max_abs", "torque_peak", "torque_rms",
                 "saturation_fraction", "chattering"}


def run_cli(*args: str) -> subprocess.CompletedProcess[str]:
    exe = shutil.which("exoconsole", path=str(Path(sys.executable).parent))
    cmd = [exe] if exe else [sys.executable, "-m", "server.cli"]
    return subprocess.run([*cmd, *args], capture_output=True, text=True, timeout=300,
                          check=False)


def test_simulate_json_has_config_and_metrics_schema() -> None:
    out = run_cli("simulate", "--routine", "gait", "--controller", "pd", "--duration", "4",
                  "--seed", "3", "--json")
    assert out.returncode == 0, out.stderr
    doc = json.loads(out.stdout)
    assert doc["config"]["controller"] == "pd" and doc["config"]["seed"] == 3
    assert set(doc["metrics"]["joints"]) == {"hip", "knee"}
    for joint in doc["metrics"]["joints"].values():
        assert set(joint) >= METRIC_FIELDS
    assert doc["metrics"]["units"]["mae"] == "rad"
    assert doc["metrics"]["window"]["end"] > doc["metrics"]["window"]["start"]


def test_simulate_both_legs_prefixes_joints(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["simulate", "--routine", "acl", "--legs", "both", "--duration", "5",
                 "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert set(doc["metrics"]["joints"]) == {"left_knee", "left_ankle", "right_knee",
                                             "right_ankle"}


def test_paper_conditions_flag(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["simulate", "--routine", "gait", "--paper-conditions", "--controller", "pd",
                 "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["config"]["paper_conditions"] is True
    assert doc["protocol"]["cycles"] == 5 and doc["disturbance"]["kind"] == "paper"


def test_gain_override_reaches_the_controller(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["simulate", "--routine", "gait", "--controller", "pd", "--duration", "2",
                 "--gain", "kp=30,12", "--gain", "gravity_compensation=true", "--json"]) == 0
    gains = json.loads(capsys.readouterr().out)["legs"]["right"]["controller"]["gains"]
    assert gains["kp"] == [30.0, 12.0] and gains["gravity_compensation"] is True


@pytest.mark.parametrize(("args", "needle"), [
    (["--amplitude", "3"], "amplitude = 3 is outside the allowed range 0 to 1"),
    (["--controller", "pd", "--gain", "kp=-5,1"], "kp[0] = -5"),
    (["--uncertainty", "2"], "uncertainty"),
    (["--gain", "nonsense"], "NAME=VALUE"),
])
def test_bad_input_exits_2_naming_the_field(args: list[str], needle: str,
                                            capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["simulate", "--routine", "gait", *args]) == 2
    err = capsys.readouterr().err
    assert needle in err and "Traceback" not in err


def test_table_output_for_people() -> None:
    out = run_cli("simulate", "--routine", "acl", "--duration", "3")
    assert out.returncode == 0, out.stderr
    assert "MAE °" in out.stdout and "knee" in out.stdout and "ankle" in out.stdout
    assert "metrics window" in out.stdout


def test_controllers_catalogue(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["controllers"]) == 0
    cat = json.loads(capsys.readouterr().out)
    assert {row["name"] for row in cat["antsmc"]} >= {"a", "b", "K", "eta", "mu1", "dead_zone"}


def test_bench_reports_a_real_time_factor_per_controller(capsys: pytest.CaptureFixture[str]
                                                         ) -> None:
    """Shape only: speed targets are measured by `exoconsole bench`, never asserted here."""
    assert main(["bench", "--json", "--duration", "1", "--runs", "1"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert {c["controller"] for c in report["cases"]} == set(default_catalogue().names)
    assert {"thosmc", "antsmc", "pd", "smc", "aitsmc"} <= set(default_catalogue().names)
    assert all(c["real_time_factor_median"] > 0 for c in report["cases"])


def test_unwritable_save_is_refused_before_running(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["simulate", "--routine", "acl", "--save", "/nonexistent-dir/x.npz"]) == 2
    assert "--save" in capsys.readouterr().err


def test_save_writes_every_sample(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    import numpy as np

    out = tmp_path / "run.npz"
    assert main(["simulate", "--routine", "gait", "--duration", "2", "--save", str(out)]) == 0
    data = np.load(out)
    t = data["right/t"]
    assert data["right/tau_cmd"].shape == (t.size, 2)
    assert json.loads(str(data["summary_json"]))["duration"] == pytest.approx(t[-1], abs=1e-9)


def test_run_drives_a_session_through_the_runtime(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["run", "--pace", "fast", "--duration", "2", "--fault", "nan@3", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert [s for s in report["states"] if s != "idle"][:2] == ["lead_in", "running"]
    assert report["outcome"]["state"] == "faulted"
    assert report["outcome"]["fault"] == "sensor_nan"
    assert report["flight_recorder"]["samples"] > 0


def test_a_fast_run_estops_at_session_time_and_says_an_acknowledge_came_too_late(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """``--estop-at`` counts the session's own time, and the e-stop is a scheduled command the
    loop applies in the very period 5 s after the start, not when a poller sees the time
    pass; an ``--ack-after`` that comes once the stopped session has ended is said, not a
    broken pipe (exit code 2)."""
    import numpy as np

    out = tmp_path / "estop.npz"
    assert main(["run", "--pace", "fast", "--routine", "acl", "--duration", "12",
                 "--estop-at", "5", "--ack-after", "30", "--save", str(out), "--json"]) == 0
    captured = capsys.readouterr()
    assert "acknowledge not sent: the session had already ended" in captured.err
    report = json.loads(captured.out)
    assert report["outcome"]["state"] == "estopped"
    samples = np.load(out)["samples"]
    started = samples["period"][samples["state"] != 0][0]  # the first period out of idle
    stop = next(iter(report["legs"].values()))["stop_period"]
    # The period of the start is session time 0; the e-stop's is the first whose session
    # time reaches 5 s: 5 s / 1 ms = 5000 periods later, exactly (no period is skipped at
    # the fast pace).
    assert stop - started == 5000


def test_ack_after_needs_an_estop_and_a_sane_delay(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["run", "--pace", "fast", "--ack-after", "2"]) == 2
    assert "--ack-after" in capsys.readouterr().err
    assert main(["run", "--pace", "fast", "--estop-at", "1", "--ack-after", "-1"]) == 2
    assert "--ack-after" in capsys.readouterr().err


def test_run_refuses_a_malformed_fault(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["run", "--fault", "nan"]) == 2
    assert "--fault" in capsys.readouterr().err
    assert main(["run", "--torque-cap", "30,1"]) == 2
    assert "torque_cap[0]" in capsys.readouterr().err


def test_bench_estop_and_loop_report_their_figures(capsys: pytest.CaptureFixture[str]) -> None:
    """Shape only: the targets are measured by the benchmarks, never asserted here."""
    assert main(["bench", "estop", "--trials", "2", "--json"]) == 0
    estop = json.loads(capsys.readouterr().out)
    assert estop["trials"] == 2 and 0 <= estop["periods_to_hold"]["max"] < 1000
    assert main(["bench", "loop", "--duration", "1", "--no-load", "--json"]) == 0
    loop = json.loads(capsys.readouterr().out)
    assert set(loop["lateness_us"]) == {"p50", "p99", "p99_9", "max"}
    # A loop that cannot keep 1 kHz on a loaded test machine stops itself on its timing
    # rule; the bench then reports that fault and the samples up to it (any other fault fails).
    if loop["fault"] in ("overrun", "stall"):
        assert loop["final_state"] == "faulted" and loop["samples_recorded"] > 0, loop
    else:
        assert loop["fault"] in (None, "none"), loop
        assert loop["samples_recorded"] > 1000


def test_faults_reports_the_campaign(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["faults", "--duration", "4", "--fault", "nan@3", "--fault", "estop_button@3",
                 "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)["rows"]
    assert [r["latched"] for r in rows] == ["sensor_nan", "estop_input"]
    assert [r["stop_category"] for r in rows] == ["0", "1"]
    assert all(r["samples_before_onset_complete"] for r in rows)
    assert all(r["torque_applied_at_end"] == [0.0, 0.0] for r in rows)


def test_run_drives_both_legs_through_the_runtime(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["run", "--routine", "gait", "--controller", "thosmc", "--legs", "both",
                 "--pace", "fast", "--duration", "2", "--fault", "nan@3:0:0:1",
                 "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["outcome"]["fault"] == "sensor_nan"
    legs = report["legs"]
    assert set(legs) == {"left", "right"}
    assert legs["left"]["samples"] == legs["right"]["samples"]
    assert legs["left"]["stop_period"] == legs["right"]["stop_period"] is not None
    assert report["skipped_periods"] == {"count": 0, "gaps": []}


def test_run_drives_series_elastic_joints_on_both_legs(capsys: pytest.CaptureFixture[str]
                                                       ) -> None:
    assert main(["run", "--routine", "gait", "--plant", "sea", "--legs", "both",
                 "--pace", "fast", "--duration", "6", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["config"]["session"]["plant"] == "sea"
    assert report["outcome"]["state"] == "finished", report["outcome"]["message"]
    assert main(["run", "--routine", "acl", "--plant", "sea", "--pace", "fast"]) == 2
    assert "--plant" in capsys.readouterr().err


def test_a_fractional_fault_joint_is_refused_with_the_field_named(
        capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["run", "--fault", "spasm@3:10:0.5"]) == 2
    assert "faults[0].joint" in capsys.readouterr().err


def test_bench_estop_for_both_legs_reports_each_legs_hold(
        capsys: pytest.CaptureFixture[str]) -> None:
    """Shape only: the targets are measured by the benchmarks, never asserted here."""
    assert main(["bench", "estop", "--trials", "2", "--legs", "both", "--json"]) == 0
    estop = json.loads(capsys.readouterr().out)
    assert estop["legs"] == 2
    assert set(estop["periods_to_hold_per_leg"]) == {"left", "right"}
    assert "skipped_periods" in estop
