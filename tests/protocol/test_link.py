"""The pure link model: loss, latency and jitter draws, range with relays, smoke on the line of sight."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from comms.link import (
    BASE,
    LinkParams,
    LinkStats,
    base_links,
    direction_params,
    draw,
    frame_bytes,
    merge_stats,
    smoke_on_line,
)
from core.config import ConfigError, load, parse_link_spec


@pytest.mark.parametrize("loss", [0.0, 0.1, 0.3, 0.5, 0.8, 1.0])
def test_delivered_fraction_is_one_minus_loss_within_3_sigma(loss):
    n = 200_000
    ok, _ = draw(LinkParams(loss=loss), 123, "up", 7, np.arange(n) % 250 + 1, 0, np.arange(n))
    p = 1 - loss
    sigma = math.sqrt(p * (1 - p) / n)
    assert abs(ok.mean() - p) <= 3 * sigma + 1e-12


def test_latency_without_jitter_is_exact_and_jitter_stays_in_bounds():
    n = 50_000
    _, delay = draw(LinkParams(latency=7), 1, "down", 3, 0, np.arange(n) + 1)
    assert np.all(delay == 7)
    _, delay = draw(LinkParams(latency=5, jitter=2), 1, "down", 3, 0, np.arange(n) + 1)
    assert delay.min() == 3 and delay.max() == 7
    assert sorted(np.unique(delay).tolist()) == [3, 4, 5, 6, 7]  # every value in the window occurs
    assert abs(delay.mean() - 5) < 0.05
    _, delay = draw(LinkParams(latency=1, jitter=4), 1, "down", 3, 0, np.arange(n) + 1)
    assert delay.min() == 0 and delay.max() == 5  # never below zero


def test_draws_are_a_pure_function_of_their_counters():
    a = draw(LinkParams(loss=0.5, latency=2, jitter=1), 9, "peer", 11, np.arange(100), 5, 3)
    b = draw(LinkParams(loss=0.5, latency=2, jitter=1), 9, "peer", 11, np.arange(100), 5, 3)
    c = draw(LinkParams(loss=0.5, latency=2, jitter=1), 9, "peer", 12, np.arange(100), 5, 3)
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])
    assert not np.array_equal(a[0], c[0])
    up, _ = draw(LinkParams(loss=0.5), 9, "up", 11, np.arange(1000), 0)
    down, _ = draw(LinkParams(loss=0.5), 9, "down", 11, np.arange(1000), 0)
    assert not np.array_equal(up, down)  # directions draw independently


def test_smoke_raises_the_loss_per_burning_cell():
    p = LinkParams(loss=0.2, smoke=0.1)
    assert p.loss_probability(0) == pytest.approx(0.2)
    assert p.loss_probability(3) == pytest.approx(1 - 0.8 * 0.9**3)
    n = 100_000
    ok, _ = draw(p, 5, "up", 0, np.arange(n) + 1, 0, 0, np.full(n, 5))
    expected = 0.8 * 0.9**5
    assert abs(ok.mean() - expected) <= 3 * math.sqrt(expected * (1 - expected) / n)


def test_smoke_on_line_counts_each_burning_cell_on_the_segment_once():
    cells = np.zeros((20, 20), dtype=np.uint8)
    cells[5, 3:9] = 2  # a burning row y = 5, x = 3..8
    count = smoke_on_line(cells, np.array([0, 0, 0]), np.array([5, 0, 5]), np.array([19, 19, 2]),
                          np.array([5, 0, 5]), burning=2)
    assert count.tolist() == [6, 0, 0]
    diag = np.zeros((20, 20), dtype=np.uint8)
    diag[np.arange(10), np.arange(10)] = 2
    assert smoke_on_line(diag, [0], [0], [9], [9], 2).tolist() == [10]
    assert smoke_on_line(diag, [9], [9], [0], [0], 2).tolist() == [10]  # symmetric


def test_base_links_relay_through_the_nearest_linked_drone():
    # base at (0, 0), range 10: drone 0 at 8 links to the base, drone 1 at 16 through 0, drone 2 at 24
    # through 1, drone 3 at 50 has nobody in range.
    x = np.array([8, 16, 24, 50])
    y = np.zeros(4, dtype=np.int64)
    alive = np.ones(4, dtype=bool)
    parent = base_links(x, y, alive, 0, 0, 10.0)
    assert parent.tolist() == [BASE, 0, 1, -2]
    alive[1] = False  # the relay is lost: the chain breaks behind it
    assert base_links(x, y, alive, 0, 0, 10.0).tolist() == [BASE, -2, -2, -2]
    assert base_links(x, y, np.ones(4, dtype=bool), 0, 0, 0.0).tolist() == [BASE] * 4  # 0 = unlimited


def test_link_config_per_direction_overrides_and_errors():
    cfg = load(None, {"link": parse_link_spec("loss=0.3,latency=5,up.loss=0.1,peer.range=12,mode=gossip")})
    assert cfg.link.mode == "gossip"
    assert direction_params(cfg.link, "up") == LinkParams(loss=0.1, latency=5)
    assert direction_params(cfg.link, "down") == LinkParams(loss=0.3, latency=5)
    assert direction_params(cfg.link, "peer") == LinkParams(loss=0.3, latency=5, range=12.0)
    with pytest.raises(ConfigError, match="link.loss"):
        load(None, {"link": {"loss": 1.5}})
    with pytest.raises(ConfigError, match="link.up.latency"):
        load(None, {"link": {"up": {"latency": -1}}})
    with pytest.raises(ConfigError, match="link.down.delay"):
        load(None, {"link": {"down": {"delay": 1}}})
    with pytest.raises(ConfigError, match="direction"):
        parse_link_spec("sideways.loss=0.1")
    with pytest.raises(ConfigError, match="key=value"):
        parse_link_spec("loss")


def test_link_section_loads_from_toml(tmp_path):
    f = tmp_path / "s.toml"
    f.write_text('[link]\nmode = "local"\nloss = 0.2\n[link.down]\nlatency = 3\n')
    cfg = load(f, {"link": parse_link_spec("down.jitter=1")})  # the CLI adds to [link.down], keeps latency
    assert cfg.link.mode == "local"
    assert direction_params(cfg.link, "down") == LinkParams(loss=0.2, latency=3, jitter=1)


def test_frame_bytes_are_the_mavlink2_frames_of_the_map_messages():
    assert frame_bytes("up") == 29  # EMBER_FIRE_DETECTION: 17-byte payload + 12
    assert frame_bytes("peer") == 30  # EMBER_MAP_GOSSIP: 18 + 12
    assert frame_bytes("down", signed=True) == frame_bytes("down") + 13


def test_stats_merge_adds_counts_and_recomputes_fractions():
    a, b = LinkStats(sent=10, delivered=7, dropped=3, ticks=5, drones=2), LinkStats(sent=30, delivered=3,
                                                                                     dropped=27, ticks=5, drones=2)
    a.add_delays(np.zeros(7, dtype=np.int64))
    b.add_delays(np.full(3, 2))
    merged = merge_stats([{"up": a.to_dict()}, {"up": b.to_dict()}])["up"]
    assert merged["sent"] == 40 and merged["delivered"] == 10 and merged["delivered_fraction"] == 0.25
    assert merged["delay_ticks"] == {"0": 7, "2": 3}


@settings(max_examples=30, deadline=None)
@given(loss=st.floats(0, 1), latency=st.integers(0, 20), jitter=st.integers(0, 5), seed=st.integers(0, 2**40))
def test_delay_is_always_within_latency_plus_minus_jitter(loss, latency, jitter, seed):
    _, delay = draw(LinkParams(loss=loss, latency=latency, jitter=jitter), seed, "peer", 1, np.arange(200), 1)
    assert delay.min() >= max(latency - jitter, 0) and delay.max() <= latency + jitter
