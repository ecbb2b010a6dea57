"""`emberswarm bench envelope` runs and reports every payload kind and both arms of the trainer (no timing
asserted: timing lives in the bench's JSON)."""

from core.config import Config
from emberswarm.bench.envelope import seal_open_costs, trainer_online, world_seal_ms_per_tick


def test_seal_open_reports_every_payload_kind():
    costs = seal_open_costs(repeats=3)
    assert set(costs) == {"status", "snapshot", "policy", "transitions", "gossip"}
    assert all(c["bytes"] > 0 and c["seal_us"] > 0 and c["open_us"] > 0 for c in costs.values())
    assert costs["snapshot"]["bytes"] > costs["status"]["bytes"]


def test_trainer_online_takes_every_batch_in_both_arms():
    cfg = Config()
    cfg.train.hidden, cfg.train.learning_starts, cfg.train.batch = [16, 8], 64, 32
    r = trainer_online(cfg, rounds=2, batches=10)
    assert len(r["transitions_per_s_bare"]) == len(r["transitions_per_s_sealed"]) == len(r["drop_pct"]) == 2
    assert min(r["transitions_per_s_bare"] + r["transitions_per_s_sealed"]) > 0
    assert len(r["envelope_share_pct"]) == 2 and min(r["receive_ms_sealed"]) > 0


def test_the_world_seals_a_status_every_tick_and_a_snapshot_every_tenth():
    from nodes.world import SNAPSHOT_EVERY

    small, large = world_seal_ms_per_tick(40, 5, repeats=3), world_seal_ms_per_tick(200, 5, repeats=3)
    assert large["snapshot_bytes"] > 20 * small["snapshot_bytes"]  # the snapshot grows with the grid's cells
    for r in (small, large):
        per_tick_us = r["status_seal_us"] + r["snapshot_seal_us"] / SNAPSHOT_EVERY
        assert abs(1000.0 * r["world_seal_ms_per_tick"] - per_tick_us) <= 0.5, r
