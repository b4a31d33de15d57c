"""How much do the rewrites a judge may learn from tell about the held-out ones?

Before training a verifier or advisor on LIBERO-Plus's `train` rewrites to judge the `eval` ones,
measure what the words alone carry: each held-out rewrite is matched to the task of its nearest
learnable rewrite (TF-IDF cosine over content words; the canonical instructions count as learnable
too). A learned judge that reads words no better than this cannot be expected to do better; the
policy's own greedy plan is the floor to beat (`benchmarks/plan_choice.py`).

Run: `python benchmarks/rewrite_knowledge.py --suite libero_goal --learn tune,train --held-out eval`
(one JSON line: accuracy over all tasks of the suite, and over the pick-and-place tasks only);
`--learn canonical` matches against the canonical instructions alone, what the policy was trained on.
"""

from __future__ import annotations

import argparse
import json
import math
import re
from collections import Counter

STOP = frozenset(
    ["the", "a", "an", "on", "of", "to", "in", "and", "it", "please", "put", "place", "into", "onto", "for", "you", "could", "can", "me", "is", "be", "that", "with", "used", "would", "i", "id", "like", "if", "this", "there"]
)


def words(text: str) -> list[str]:
    """Lower-case content words of `text`."""
    return [w for w in re.findall(r"[a-z]+", text.lower()) if w not in STOP]


def nearest_task(query: str, learn: dict[str, list[str]], tasks: list[str]) -> str:
    """The task (among `tasks`) of the learnable text closest to `query` by TF-IDF cosine."""
    docs = {t: [words(x) for x in learn[t]] + [words(t)] for t in learn}
    df = Counter(w for ds in docs.values() for d in ds for w in set(d))
    n = sum(len(ds) for ds in docs.values())

    def vec(ws: list[str]) -> dict[str, float]:
        return {w: c * math.log((n + 1) / (df.get(w, 0) + 1)) for w, c in Counter(ws).items()}

    def cos(a: dict[str, float], b: dict[str, float]) -> float:
        dot = sum(v * b.get(w, 0.0) for w, v in a.items())
        return dot / (math.sqrt(sum(v * v for v in a.values())) * math.sqrt(sum(v * v for v in b.values())) + 1e-12)

    q = vec(words(query))
    return max(tasks, key=lambda t: max(cos(q, vec(d)) for d in docs[t]))


def main(argv: list[str] | None = None) -> None:
    from etts.data.rewrites import rewrite_table

    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument("--suite", default="libero_goal")
    ap.add_argument("--learn", default="tune,train",
                    help="rewrite splits a judge may learn from (`canonical`: the canonical instructions alone, what the policy saw)")
    ap.add_argument("--held-out", default="eval", help="rewrite splits to match")
    args = ap.parse_args(argv)
    held = rewrite_table(f"{args.suite}:{args.held_out}")
    learn = {t: [] for t in held} if args.learn == "canonical" else rewrite_table(f"{args.suite}:{args.learn}")
    picks = [t for t in learn if t.startswith("put ")]
    out: dict[str, object] = {"suite": args.suite, "learn": args.learn, "held_out": args.held_out}
    for name, tasks in (("all_tasks", list(learn)), ("pick_and_place", picks)):
        hits = [nearest_task(x, learn, tasks) == t for t in picks for x in held.get(t, [])]
        out[name] = {"right": sum(hits), "of": len(hits), "accuracy": round(sum(hits) / max(1, len(hits)), 3)}
    print(json.dumps(out))


if __name__ == "__main__":
    main()
