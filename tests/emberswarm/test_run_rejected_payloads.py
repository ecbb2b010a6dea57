"""`run` adds up the payloads refused by reason over every process of the mission (issue 44)."""

import json
from collections import Counter

from emberswarm.run import _rejected_payloads


def test_every_process_count_is_added_by_reason(tmp_path):
    (tmp_path / "logs").mkdir()
    (tmp_path / "logs" / "agent-000.stats.json").write_text(json.dumps({"rejected_payloads": {"unsigned": 3}}))
    (tmp_path / "logs" / "agent-001.stats.json").write_text(json.dumps({"rejected_payloads": {"unsigned": 1,
                                                                                              "replay": 2}}))
    (tmp_path / "logs" / "agent-002.stats.json").write_text("{truncated")  # a process killed mid-write
    (tmp_path / "trainer_status.json").write_text(json.dumps({"rejected_payloads": {"wrong_sender": 5}}))
    world = {"rejected_payloads": {"bad_tag": 7}}
    total = _rejected_payloads(world, tmp_path, Counter({"stale": 1, "unsigned": 1}))
    assert total == {"bad_tag": 7, "replay": 2, "stale": 1, "unsigned": 5, "wrong_sender": 5}
    assert list(total) == sorted(total)


def test_a_clean_mission_counts_nothing(tmp_path):
    assert _rejected_payloads({}, tmp_path) == {}
