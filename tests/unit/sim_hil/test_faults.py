"""Tests of fault-injection parsing and the runtime fault models (sim_hil.faults)."""

from __future__ import annotations

import numpy as np
import pytest

from flightstack.core.errors import ConfigError
from sim_hil.faults import (
    FaultConfig,
    Gust,
    LinkFaultConfig,
    LinkFaults,
    WindConfig,
    WindField,
    in_any_window,
)

FULL = """
[link]
packet_loss_pct = 2.0
latency_s = 0.02
jitter_s = 0.005
down = [[30.0, 32.5]]

[crtp]
packet_loss_pct = 10

[multiranger]
dropout_pct = 1.0
spike_pct = 0.5
dead = [[12.0, 13.0]]

[lidar]
dropout_pct = 3

[mocap]
loss = [[20.0, 22.0]]
dropout_pct = 0.5
extra_latency_s = 0.01

[wind]
mean_m_s = [0.3, 0.0, 0.0]
turbulence_sigma_m_s = 0.1
turbulence_time_constant_s = 2.0
[[wind.gusts]]
start_s = 15.0
duration_s = 2.0
velocity_m_s = [1.5, 0.0, 0.0]

[battery]
initial_soc = 0.6
extra_resistance_ohm = 0.05
[[battery.sag]]
start_s = 40.0
end_s = 45.0
drop_v = 0.3
"""


def test_full_file_parses_to_the_expected_config() -> None:
    cfg = FaultConfig.from_toml(FULL)
    assert cfg.link("mavlink") == LinkFaultConfig(2.0, 0.02, 0.005, ((30.0, 32.5),))
    assert cfg.link("can") == cfg.link("mavlink")
    assert cfg.link("crtp") == LinkFaultConfig(10.0, 0.02, 0.005, ((30.0, 32.5),))  # override
    assert cfg.multiranger.dropout_pct == 1.0
    assert cfg.multiranger.spike_pct == 0.5
    assert cfg.multiranger.dead_windows == ((12.0, 13.0),)
    assert cfg.lidar.dropout_pct == 3.0
    assert cfg.mocap.loss_windows == ((20.0, 22.0),)
    assert cfg.mocap.extra_latency_s == 0.01
    assert cfg.wind.mean_m_s == (0.3, 0.0, 0.0)
    assert cfg.wind.gusts == (Gust(15.0, 2.0, (1.5, 0.0, 0.0)),)
    assert cfg.battery.initial_soc == 0.6
    assert cfg.battery.sag == ((40.0, 45.0, 0.3),)
    assert cfg.battery.sag_v(42.0) == 0.3
    assert cfg.battery.sag_v(45.0) == 0.0


def test_empty_file_breaks_nothing() -> None:
    cfg = FaultConfig.from_toml("")
    assert cfg.link("mavlink") == LinkFaultConfig()
    assert cfg.link("crtp") == LinkFaultConfig()
    assert cfg.wind == WindConfig()


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("[link]\npacket_los_pct = 2", "link.packet_los_pct"),
        ("[radio]\nx = 1", "radio"),
        ("[[wind.gusts]]\nstart_s = 1\nspeed = 3", r"wind.gusts\[0\].speed"),
        ("[battery]\nsoc = 1", "battery.soc"),
        ("[mocap]\nloss = [[2.0, 1.0]]", "window"),
        ("[link]\npacket_loss_pct = 120", "percentage"),
        ("[link]\nlatency_s = 'fast'", "must be a number"),
        ("[wind]\nmean_m_s = [1, 2]", r"\[x, y, z\]"),
        ("[link]\ndown = [1, 2]", r"\[\[start_s, end_s\]"),
        ("[battery]\ninitial_soc = 1.5", "initial_soc"),
        ("[link]\npacket_loss_pct = true", "must be a number"),
        ("[crtp]\nretransmits = 1.5", "whole number"),
        ("[crtp]\nretransmits = 20", "ARC"),
        ("link = 3", "must be a table"),
        ("[link\n", "not valid TOML"),
    ],
)
def test_bad_files_raise_config_error_naming_the_problem(text: str, match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        FaultConfig.from_toml(text)


def test_load_reports_unreadable_files(tmp_path) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(ConfigError, match="cannot read"):
        FaultConfig.load(tmp_path / "missing.toml")
    path = tmp_path / "f.toml"
    path.write_text("[mocap]\ndropout_pct = 1\n", encoding="utf-8")
    assert FaultConfig.load(path).mocap.dropout_pct == 1.0


def test_link_faults_drop_at_the_configured_rate_and_in_down_windows() -> None:
    now = [0.0]
    faults = LinkFaults(LinkFaultConfig(5.0, down=((1.0, 2.0),)), np.random.default_rng(0),
                        lambda: now[0])  # fmt: skip
    rng = np.random.default_rng(1)
    drops = [faults.drop(rng) for _ in range(20000)]
    assert np.mean(drops) == pytest.approx(0.05, abs=0.006)
    now[0] = 1.5
    assert faults.is_down(1.5)
    assert all(faults.drop(rng) for _ in range(100))
    now[0] = 2.0
    assert not faults.is_down(2.0)
    assert faults.enabled
    assert not LinkFaults(LinkFaultConfig(), rng).enabled


def test_link_delay_has_the_configured_mean_and_is_never_negative() -> None:
    faults = LinkFaults(LinkFaultConfig(latency_s=0.02, jitter_s=0.01), np.random.default_rng(3))
    delays = np.array([faults.delay_s() for _ in range(5000)])
    assert delays.min() >= 0.0
    assert delays.mean() == pytest.approx(0.02, abs=0.001)
    assert LinkFaults(LinkFaultConfig(latency_s=0.1), np.random.default_rng(3)).delay_s() == 0.1


def test_gust_is_one_minus_cosine_shaped() -> None:
    g = Gust(10.0, 2.0, (2.0, 0.0, 0.0))
    assert g.at(9.9) == 0.0
    assert g.at(12.1) == 0.0
    assert g.at(11.0) == pytest.approx(1.0)
    assert g.at(10.5) == pytest.approx(0.5)


def test_wind_field_mean_turbulence_and_gusts() -> None:
    cfg = WindConfig((1.0, 0.0, 0.0), 0.3, 0.5, (Gust(5.0, 1.0, (0.0, 2.0, 0.0)),))
    wind = WindField(cfg, np.random.default_rng(4))
    samples = np.array([wind.update(i * 0.01, 0.01) for i in range(1, 20001)])
    quiet = np.r_[samples[:400], samples[700:]]
    assert quiet[:, 0].mean() == pytest.approx(1.0, abs=0.05)
    assert quiet[:, 2].std() == pytest.approx(0.3, rel=0.15)
    assert samples[549, 1] > 1.4  # gust peak at t = 5.5 s
    calm = WindField(WindConfig(), np.random.default_rng(0))
    assert calm.update(1.0, 0.01) == (0.0, 0.0, 0.0)


def test_windows_are_half_open() -> None:
    assert in_any_window(((1.0, 2.0),), 1.0)
    assert not in_any_window(((1.0, 2.0),), 2.0)
    with pytest.raises(ConfigError, match="unknown link"):
        FaultConfig().link("wifi")


def test_link_layer_retransmits_leave_the_loss_of_every_try() -> None:
    # 20 % loss per radio transmission, resent 3 times: 0.2^4 = 0.16 % reach the protocol.
    rng = np.random.default_rng(7)
    plain = LinkFaults(LinkFaultConfig(20.0), rng)
    radio = LinkFaults(LinkFaultConfig(20.0, retransmits=3), rng)
    n = 100_000
    assert sum(plain.drop(rng) for _ in range(n)) / n == pytest.approx(0.20, abs=0.01)
    assert sum(radio.drop(rng) for _ in range(n)) / n == pytest.approx(0.0016, abs=0.0006)
    # A down window is lost whatever the radio retries.
    down = LinkFaults(LinkFaultConfig(retransmits=3, down=((0.0, 5.0),)), rng, lambda: 1.0)
    assert down.drop(rng)


def test_the_crtp_table_inherits_the_link_loss_and_adds_its_retransmits() -> None:
    cfg = FaultConfig.from_toml("[link]\npacket_loss_pct = 20\n[crtp]\nretransmits = 3\n")
    assert cfg.link("crtp").packet_loss_pct == 20.0
    assert cfg.link("crtp").retransmits == 3
    assert cfg.link("mavlink").retransmits == 0
