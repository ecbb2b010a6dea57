import json

from emberswarm.bench.protocol import run_bench


def test_run_bench_is_json():
    r = run_bench(seconds=0.05)
    json.dumps(r)
    assert r["bytes_observation_frame"] <= 12 + 151 and r["bytes_action_frame"] <= 22
    assert r["observation_roundtrips_per_s"] > 0 and r["action_roundtrips_per_s"] > 0
