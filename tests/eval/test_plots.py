"""Report figures: SR-vs-latency labels stay inside the axes, never overlap, and coincident arms share one."""

from __future__ import annotations

from etts.eval.report.metrics import ArmSummary
from etts.eval.report.plots import sr_vs_latency_figure


def _arm(name: str, sr: float, step_ms: float, group: str = "method") -> ArmSummary:
    return ArmSummary(arm=name, episodes=10, successes=int(10 * sr), errors=0, success_rate=sr,
                      ci=(max(sr - 0.2, 0.0), min(sr + 0.2, 1.0)), mean_steps=40.0, decision_latency_mean=0.002,
                      decision_latency_p50=0.002, decision_latency_p95=0.003, samples_per_decision=4.0,
                      engine_overhead_ms=0.1, group=group, step_latency_mean=step_ms / 1e3)


def test_labels_are_inside_the_axes_apart_and_coincident_arms_share_one():
    arms = [_arm("base", 0.0, 0.2), _arm("wo_history", 1.0, 1.0, "ablation"), _arm("etts", 1.0, 1.0),
            _arm("wo_joint_scoring", 0.9, 1.05, "ablation"), _arm("wo_epsilon_greedy", 0.9, 1.1, "ablation"),
            _arm("a_long_arm_name_at_the_right_edge", 0.5, 2.2)]
    fig = sr_vs_latency_figure(arms)
    ax = fig.axes[0]
    renderer = fig.canvas.get_renderer()
    labels = [t for t in ax.texts]
    assert sorted(t.get_text() for t in labels) == sorted(
        ["base", "wo_history, etts", "wo_joint_scoring", "wo_epsilon_greedy", "a_long_arm_name_at_the_right_edge"])
    frame = ax.get_window_extent(renderer)
    boxes = [t.get_window_extent(renderer) for t in labels]
    for b in boxes:
        assert frame.x0 <= b.x0 and b.x1 <= frame.x1 and frame.y0 <= b.y0 and b.y1 <= frame.y1
    assert not any(a.overlaps(b) for i, a in enumerate(boxes) for b in boxes[i + 1:])
    legend = ax.get_legend().get_window_extent(renderer)
    assert legend.x0 >= frame.x1  # beside the axes, over no point
