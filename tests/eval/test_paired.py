"""Paired comparison: exact McNemar p-values against known values, pairing on shared episodes."""

from __future__ import annotations

import json

import pytest

from etts.eval.report.metrics import format_table, summarize_store
from etts.eval.report.paired import compare, format_p, mcnemar_exact
from etts.eval.store.results import EpisodeKey, EpisodeResult, ResultsStore
from etts.eval.store.rows import EpisodeRow


@pytest.mark.parametrize(
    ("wins", "losses", "p"),
    [
        (0, 0, 1.0),
        (3, 3, 1.0),
        (0, 5, 0.0625),  # 2 / 2^5
        (1, 9, 0.021484375),  # 2 * (1 + 10) / 2^10
        (7, 15, 0.1338),  # scipy.stats.binomtest(7, 22).pvalue
        (2, 45, 2 * 1129 / 2**47),  # 1 + 47 + 1081 = C(47, 0) + C(47, 1) + C(47, 2)
    ],
)
def test_mcnemar_exact_matches_the_binomial_test(wins, losses, p):
    assert mcnemar_exact(wins, losses) == pytest.approx(p, rel=1e-3, abs=0)
    assert mcnemar_exact(losses, wins) == mcnemar_exact(wins, losses)


def test_mcnemar_rejects_negative_counts():
    with pytest.raises(ValueError, match="non-negative"):
        mcnemar_exact(-1, 3)


def test_format_p():
    assert format_p(0.1338) == "p = 0.13"
    assert format_p(0.0042) == "p = 0.004"
    assert format_p(1e-6) == "p < 0.001"


def _ep(arm, task, episode, success, status="ok", seed=7):
    return EpisodeRow(arm, task, episode, seed, bool(success), status=status)


def test_compare_counts_discordant_episodes_on_shared_ones_only():
    rows = [
        _ep("base", "t/0", 0, 1), _ep("etts", "t/0", 0, 1),  # both solve: not discordant
        _ep("base", "t/0", 1, 0), _ep("etts", "t/0", 1, 1),  # etts alone
        _ep("base", "t/1", 0, 1), _ep("etts", "t/1", 0, 0),  # base alone
        _ep("base", "t/1", 1, 0), _ep("etts", "t/1", 1, 1),  # etts alone
        _ep("etts", "t/1", 2, 1),  # base did not run it
        _ep("base", "t/1", 3, 1), _ep("etts", "t/1", 3, 0, status="error"),  # an error is not a pair
        _ep("base", "t/1", 4, 1, seed=8), _ep("etts", "t/1", 4, 0, seed=9),  # other seeds: other episodes
    ]
    pr = compare(rows, "etts", "base")
    assert pr is not None
    assert (pr.against, pr.pairs, pr.wins, pr.losses) == ("base", 4, 2, 1)
    assert pr.p_value == 1.0
    assert pr.cell() == "+2 / −1 (p = 1.00)"
    assert compare(rows, "etts", "nobody") is None


def test_summaries_carry_the_paired_comparison_into_the_table(tmp_path):
    with ResultsStore(tmp_path / "r.sqlite") as store:
        store.set_meta("plan", {"baseline": "base"})
        for arm in ("base", "etts"):
            store.save_arm(arm, {"strategy": {"type": arm}}, position=0 if arm == "base" else 1)
        for i in range(12):
            for arm, ok in (("base", i < 3), ("etts", i < 10)):
                store.write(EpisodeResult(EpisodeKey(arm, "t/0", i, i), ok, 10, "ok", 0.1, {}))
        summaries = summarize_store(store)
    base, etts = summaries
    assert base.paired is None
    assert etts.paired is not None and (etts.paired.wins, etts.paired.losses) == (7, 0)
    assert json.loads(json.dumps(etts.as_dict()))["paired"]["wins"] == 7
    table = format_table(summaries)
    assert "paired vs base: won / lost (McNemar p)" in table
    assert "| +7 / −0 (p = 0.02) |" in table
