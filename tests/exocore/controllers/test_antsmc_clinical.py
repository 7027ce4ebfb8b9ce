"""ANTSMC on the clinical plant: the clinical additions, and the paper's law kept."""

from __future__ import annotations

import numpy as np
import pytest

from exocore.bridges.gait_hip_knee import GaitHipKneeHardwareConfig
from exocore.controllers import antsmc
from exocore.emulators.gait_rig import GAIT_RIG_PERIODS
from exocore.session import SessionConfig, default_gains, paper_config, run_session
from exocore.validation import ConfigError


def _joints(cfg: SessionConfig) -> dict[str, dict[str, float]]:
    return run_session(cfg).metrics["joints"]


def test_clinical_gait_session_tracks_without_chattering() -> None:
    # The default clinical gait session (20 % model error, 12-bit encoder + ESO).
    joints = _joints(SessionConfig(routine="gait", controller="antsmc"))
    for name, m in joints.items():
        assert m["mae_deg"] <= 0.5, (name, m["mae_deg"])
        assert m["chattering"] <= 250.0, (name, m["chattering"])
        assert m["saturation_fraction"] == 0.0


def test_paper_law_alone_chatters_on_the_clinical_plant() -> None:
    # The reason for the additions: paper 001's own set on the same session.
    joints = _joints(SessionConfig(routine="gait", controller="antsmc",
                                   gains={"K": (0.3, 0.2), "eta": 0.02, "mu1": 0.1,
                                          "dead_zone": 0.06, "velocity_layer": 0.0,
                                          "layer_pole": 0.0, "leakage": 0.0}))
    assert joints["hip"]["mae_deg"] > 1.0
    assert joints["knee"]["chattering"] > 1000.0


def test_paper_conditions_keep_the_paper_gains() -> None:
    assert default_gains("antsmc", paper=True) == antsmc.AntsmcGains()
    assert default_gains("antsmc") == antsmc.CLINICAL_GAINS
    plan_gains = run_session(paper_config("gait", "antsmc")).plan.legs[0].controller.gains
    assert plan_gains == antsmc.AntsmcGains()


def test_additions_off_are_the_paper_law_bit_for_bit() -> None:
    # Explicit zeros and the dataclass defaults give the same kernel output sample by sample.
    a = run_session(paper_config("gait", "antsmc", duration=4.0)).results["right"]
    b = run_session(paper_config("gait", "antsmc", duration=4.0,
                                 gains={"velocity_layer": 0.0, "layer_pole": 0.0,
                                        "leakage": 0.0, "beta_max": (0.0, 0.0, 0.0)})
                    ).results["right"]
    assert np.array_equal(a.tau_cmd, b.tau_cmd)


def test_leakage_bounds_the_estimate_over_a_long_session() -> None:
    base = dict(routine="gait", controller="antsmc", repetitions=12)
    with_leak = run_session(SessionConfig(**base)).results["right"]
    no_leak = run_session(SessionConfig(**base, gains={"leakage": 0.0})).results["right"]
    i = list(with_leak.internal_names).index("beta_hat0")
    assert with_leak.internals[-1, i] < 0.6 * no_leak.internals[-1, i]


def test_projection_caps_the_estimate() -> None:
    res = run_session(SessionConfig(routine="gait", controller="antsmc", duration=6.0,
                                    gains={"beta_max": (1.0, 0.5, 0.2), "leakage": 0.0})
                      ).results["right"]
    names = list(res.internal_names)
    for k, cap in enumerate((1.0, 0.5, 0.2)):
        assert res.internals[:, names.index(f"beta_hat{k}")].max() <= cap


def test_clinical_gains_are_validated() -> None:
    with pytest.raises(ConfigError, match="velocity_layer"):
        antsmc.AntsmcGains(velocity_layer=-1.0)
    with pytest.raises(ConfigError, match="layer_pole"):
        antsmc.AntsmcGains(layer_pole=5.0)


def test_a_heavy_leg_gets_a_wider_velocity_layer_and_stops_chattering() -> None:
    # Gait report-card patient 21 (105 kg, 1.77 m, 12 % model error, both legs): with the
    # layer fixed at the tuned 0.06 rad/s its torque chattered at ~330 N·m/s on the hip; the
    # inertia-scaled layer brings it inside both clinical targets.
    from dataclasses import replace

    from exocore.lab.sweep import SweepSpec, _run_patient

    spec = SweepSpec(routine="gait", controller="antsmc", patients=64, seed=0, legs="both")
    cfg = spec.session_config(spec.sample()[21])
    scaled = _run_patient(cfg).metrics
    fixed = _run_patient(replace(cfg, gains={"layer_inertia": (0.0, 0.0)})).metrics
    assert fixed["hip"]["chattering"] > 300.0
    for joint in ("hip", "knee"):
        assert scaled[joint]["chattering"] <= 250.0, joint
        assert np.degrees(scaled[joint]["mae"]) <= 0.5, joint


def test_a_lighter_leg_keeps_the_tuned_layer_bit_for_bit() -> None:
    # 50 kg, 1.65 m: nominal inertia (1.83, 0.18) kg·m², below the reference (2.3, 0.22) on
    # both joints, so the layer is never narrowed: the same commands as a fixed layer.
    from exocore.session import Patient

    base = dict(routine="gait", controller="antsmc", duration=3.0, lead_in=0.5, lead_out=0.5,
                patient=Patient(body_mass=50.0, height=1.65))
    a = run_session(SessionConfig(**base)).results["right"]
    b = run_session(SessionConfig(**base, gains={"layer_inertia": (0.0, 0.0)})).results["right"]
    assert np.array_equal(a.tau_cmd, b.tau_cmd)
    heavy = dict(base, patient=Patient(body_mass=100.0, height=1.75))
    c = run_session(SessionConfig(**heavy)).results["right"]
    d = run_session(SessionConfig(**heavy, gains={"layer_inertia": (0.0, 0.0)})).results["right"]
    assert not np.array_equal(c.tau_cmd, d.tau_cmd)


def _sea_gait(dt: float, **gains: float) -> np.ndarray:
    """[°] the worst tracking error per joint of the default gait session on paper 001's
    series elastic leg at control period ``dt``."""
    res = run_session(SessionConfig(routine="gait", controller="antsmc", plant="sea",
                                    legs="left", dt=dt, gains=gains)).results["left"]
    return np.degrees(np.abs(res.error).max(axis=0))


#: [s] the gait exoskeleton's loop periods: its hardware bridge's, one leg and both (the
#: bus and the encoders at 1 Mbit/s), and the both-legs emulated rig's floor
GAIT_BRIDGE_PERIODS = (GaitHipKneeHardwareConfig().loop_period(("left",)),
                       GaitHipKneeHardwareConfig().loop_period(("left", "right")),
                       GAIT_RIG_PERIODS[2])


@pytest.mark.parametrize("dt", GAIT_BRIDGE_PERIODS)
def test_the_layer_keeps_its_bandwidth_at_a_gait_bridges_period(dt: float) -> None:
    # Held to pole·dt ≤ κ at these periods, the layer's bandwidth fell as 1/dt and the hip
    # lagged past the supervisor's 10° at 5–6 ms (the session faulted `tracking` about 15 s
    # in); with the bandwidth kept it tracks within 6°.
    kept = _sea_gait(dt)
    assert kept.max() < 6.0, kept
    cut = _sea_gait(dt, layer_period=0.0)
    assert cut.max() > 2.0 * kept.max(), (cut, kept)
    if dt >= 0.005:
        assert cut.max() > 10.0, cut


def test_at_the_tuned_period_the_rate_aware_layer_changes_nothing() -> None:
    a = run_session(SessionConfig(routine="gait", controller="antsmc", duration=6.0)
                    ).results["right"]
    b = run_session(SessionConfig(routine="gait", controller="antsmc", duration=6.0,
                                  gains={"layer_period": 0.0, "layer_pole_max": 0.0})
                    ).results["right"]
    assert np.array_equal(a.tau_cmd, b.tau_cmd)
