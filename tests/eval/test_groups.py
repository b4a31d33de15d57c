"""Per-episode task metadata: stored with each episode, and the report's success by suite and category."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

from etts.envs.tabletop import TabletopConfig, TabletopEnv
from etts.eval.report.groups import breakdown, group_tables
from etts.eval.report.page import write_report
from etts.eval.runner import run_local
from etts.eval.store.reader import read_run
from etts.eval.store.results import ResultsStore
from etts.eval.store.rows import EpisodeRow
from etts.registry import ENVS
from etts.spec.plan import load_plan
from etts.types import TaskSpec

CATS = ("camera", "noise")


class _TaggedEnv(TabletopEnv):
    def tasks(self) -> list[TaskSpec]:
        return [dataclasses.replace(t, info={"benchmark": "libero_plus", "suite": "libero_object",
                                             "category": CATS[i % 2], "noise": {"id": i}})
                for i, t in enumerate(super().tasks())]


@ENVS.register("test_tagged")
@dataclass
class TaggedConfig(TabletopConfig):
    """The tabletop env with LIBERO-Plus-like metadata on its tasks."""

    def build(self, **context: Any) -> TabletopEnv:
        return _TaggedEnv(self)


def test_task_info_is_stored_with_each_episode_and_reported_by_category(tmp_path):
    plan = load_plan("tabletop", ["env.type=test_tagged"], episodes=1, out=str(tmp_path))
    with ResultsStore(tmp_path / "results.sqlite") as store:
        run_local(plan, store, progress=False)
        eps = read_run(store).episodes()
    assert eps and all(e.info["category"] in CATS for e in eps)
    assert {e.info["noise"]["id"] for e in eps} == set(range(len({e.task for e in eps})))
    titles = [t for t, _ in group_tables(eps)]
    assert titles == ["LIBERO-Plus: success by suite", "LIBERO-Plus: success by perturbation category"]
    md, _ = write_report(tmp_path)
    text = md.read_text()
    assert "## LIBERO-Plus: success by perturbation category" in text and "| Arm | camera | noise | All |" in text


def _ep(arm: str, category: str | None, success: bool, status: str = "ok") -> EpisodeRow:
    info = {"benchmark": "libero_plus", "category": category} if category else {}
    return EpisodeRow(arm, "t/0", 0, 0, success, status=status, info=info)


def test_breakdown_counts_finished_episodes_per_arm_and_group():
    eps = [_ep("base", "robot", True), _ep("base", "robot", False), _ep("base", "camera", False),
           _ep("etts", "robot", True), _ep("etts", "camera", True), _ep("etts", "camera", False, "error"),
           _ep("etts", None, True)]
    table = breakdown(eps, "category", ("camera", "robot"), ["base", "etts"])
    assert table is not None and table.headers == ["Arm", "camera", "robot", "All"]
    assert table.rows == [["base", "0.0 (0/1)", "50.0 (1/2)", "33.3 (1/3)"],
                          ["etts", "100.0 (1/1)", "100.0 (1/1)", "100.0 (2/2)"]]
    assert table.note == "1 episodes ended in an error and are not counted."
    assert breakdown([_ep("a", None, True)], "category", (), ["a"]) is None


def test_runs_over_several_perturbed_tasks_and_levels_get_a_table_for_each():
    def ep(arm: str, base: str, level: int, success: bool) -> EpisodeRow:
        info = {"benchmark": "libero_plus", "suite": "libero_goal", "category": "language", "base": base, "level": level}
        return EpisodeRow(arm, f"libero_goal/{level}", 0, 0, success, info=info)

    eps = [ep("base", "turn_on_the_stove", 1, True), ep("base", "put_the_bowl_on_the_plate", 5, False),
           ep("etts", "turn_on_the_stove", 1, True), ep("etts", "put_the_bowl_on_the_plate", 5, True)]
    tables = dict(group_tables(eps))
    by_task = tables["LIBERO-Plus: success by the LIBERO task perturbed"]
    assert by_task.headers == ["Arm", "put_the_bowl_on_the_plate", "turn_on_the_stove", "All"]
    assert by_task.rows[0] == ["base", "0.0 (0/1)", "100.0 (1/1)", "50.0 (1/2)"]
    assert tables["LIBERO-Plus: success by difficulty level"].headers == ["Arm", "1", "5", "All"]
    # one task, one level: nothing to break down
    assert list(dict(group_tables(eps[:1]))) == ["LIBERO-Plus: success by suite", "LIBERO-Plus: success by perturbation category"]
