import json

import pytest

from etts.bench.verifier import bench_hidden, main


def test_bench_reports_three_paths():
    from tests.backends.helpers import tiny

    out = bench_hidden(hidden=32, candidates=3, history=0, repeats=1, seed=0, built=tiny())
    assert set(out) == {"single", "batched", "prefix"} and all(v > 0 for v in out.values())


@pytest.mark.slow
def test_prefix_cache_at_least_twice_the_plain_batch(capsys):
    assert main(["--candidates", "16", "--repeats", "3"]) == 0
    result = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert set(result) == {"64", "256"}
    for size, r in result.items():
        assert r["prefix"] >= 2 * r["batched"], (size, r)
