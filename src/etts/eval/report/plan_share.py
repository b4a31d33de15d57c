"""Were an arm's lost episodes choices among its samples? Per episode of a LIBERO run: the share of
sampled traces (at decision steps) whose plan is the task's, and the share of decisions that
executed such a trace; then the lost episodes split by those shares, the executed traces by the
selection mode that chose them (accepted, explored, fallback), and how well the reasoning
verifier's S_c separates the sampled traces that plan the task from those that do not (AUROC in
closed loop: the policy's own candidates, labelled by the expert's plan).

    etts report runs/goal_plus_gate_126 --plan-share oracle_all_d1

The task's plan is the scripted expert's (`etts.eval.labels.expert_plan` at the episode's first
state: privileged, read here for the diagnosis only). Needs the LIBERO simulator.
"""

from __future__ import annotations

from collections import Counter
from pathlib import Path

from etts.eval.labels import expert_plan
from etts.eval.report.diagnostics import auroc
from etts.eval.store.reader import read_run
from etts.models.critique import same_plan
from etts.reasoning.ecot import ECOT

NEVER, ALWAYS = 0.15, 0.95  # sampled-right share below which the plan was not a choice; executed-right above which it was made


def plans_task(text: str, want: str) -> bool:
    """The trace (E-CoT text) plans `want`, as the oracle reasoning verifier compares plans."""
    return same_plan(ECOT.parse(text).fields.get("plan", ""), want)


def executed_by_mode(steps: list, want: str) -> Counter[tuple[str, bool]]:
    """(selection mode, whether the executed trace plans `want`) of each decision in `steps`."""
    out: Counter[tuple[str, bool]] = Counter()
    for s in steps:
        if s.is_decision and s.candidates and s.reasonings:
            out[s.mode, plans_task(s.reasonings[s.candidates[s.executed].reasoning_id or 0].text, want)] += 1
    return out


def expert_plans(run_config: dict, tasks: list[str], episodes: dict[str, int]) -> dict[str, str]:
    """The expert's plan of each task (`etts.eval.labels.expert_plan`), from the env the run was made with."""
    from etts.registry import ENVS

    env_cfg = dict(run_config["env"])
    cfg = ENVS.get(env_cfg.pop("type"))(**{**env_cfg, "cameras": []})
    env = cfg.build()
    try:
        plans = {t: expert_plan(env.reset(t, episodes[t], 0).privileged) for t in tasks}
    finally:
        env.close()
    unknown = [t for t, p in plans.items() if p is None]
    if unknown:
        raise ValueError(f"the scripted expert has no plan for {', '.join(unknown)}")
    return {t: str(p) for t, p in plans.items()}


def plan_share_tables(run_dir: str | Path, arm: str) -> str:
    """`etts report --plan-share ARM`: the tables above, for one arm of a LIBERO run.

    Raises:
        ValueError: the arm has no finished episode (the message names the run's arms).
    """
    import yaml

    out: list[str] = []
    with read_run(run_dir) as run:
        config = yaml.safe_load(Path(run_dir, "config.yaml").read_text())
        arm_cfg = config["arms"][arm] if "arms" in config and arm in config["arms"] else config
        eps = [e for e in run.episodes(arm) if e.ok]
        if not eps:
            raise ValueError(f"no finished episodes of arm {arm!r}; its arms: {', '.join(a.name for a in run.arms())}")
        plans = expert_plans(arm_cfg, sorted({e.task for e in eps}), {e.task: e.episode for e in eps})
        out.append("| task | episode | success | sampled traces with the task's plan | decisions that executed it | instruction |")
        out.append("|---|---|---|---|---|---|")
        kinds: Counter[str] = Counter()
        by_mode: dict[bool, Counter[tuple[str, bool]]] = {True: Counter(), False: Counter()}
        scores: list[float] = []
        right: list[bool] = []
        for e in eps:
            want = plans[e.task]
            steps = [s for s in run.episode_steps(e.key) if s.is_decision]
            sampled = []
            for st in steps:
                for r in st.reasonings:
                    sampled.append(plans_task(r.text, want))
                    if r.s_c is not None:  # scored: one point of the closed-loop AUROC
                        scores.append(r.s_c)
                        right.append(sampled[-1])
            modes = executed_by_mode(steps, want)
            by_mode[bool(e.success)].update(modes)
            n_executed, n_right = sum(modes.values()), sum(n for (_, ok), n in modes.items() if ok)
            share_s = sum(sampled) / max(1, len(sampled))
            share_e = n_right / max(1, n_executed)
            out.append(f"| {e.task} | {e.episode} | {int(e.success)} | {sum(sampled)}/{len(sampled)} | "
                       f"{n_right}/{n_executed} | {e.instruction[:60]} |")
            if not e.success:
                kinds["plan never sampled" if share_s < NEVER else "plan executed, lost" if share_e >= ALWAYS else "mixed"] += 1
    out.append(f"\nlost episodes: {sum(kinds.values())} of {len(eps)}; plan never sampled (< {NEVER:.0%} of samples): "
               f"{kinds['plan never sampled']}; plan executed (>= {ALWAYS:.0%} of decisions) and lost: "
               f"{kinds['plan executed, lost']}; mixed: {kinds['mixed']}")
    out.append("\n| selection mode | decisions (won episodes) | executed the task's plan | decisions (lost episodes) | executed the task's plan |")
    out.append("|---|---|---|---|---|")
    for mode in sorted({m for c in by_mode.values() for m, _ in c}):
        cells = []
        for won in (True, False):
            n_right, n = by_mode[won][mode, True], by_mode[won][mode, True] + by_mode[won][mode, False]
            cells += [str(n), f"{n_right / n:.1%}" if n else "–"]
        out.append(f"| {mode} | " + " | ".join(cells) + " |")
    a = auroc(scores, right)  # type: ignore[arg-type]
    out.append(f"S_c against the expert's plan, over {len(scores)} scored traces ({sum(right)} plan the task): "
               f"AUROC {'–' if a is None else f'{a:.3f}'}")
    return "\n".join(out)
