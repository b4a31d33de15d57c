"""`etts bench serve`: round-trip overhead of the websocket server over calling `TTSPolicy` in-process.

Both sides see the same observations: each control step, the same frame is decided in-process
and through a real `openpi_client.WebsocketClientPolicy` on loopback (interleaved, so machine
load affects both alike), both policies reset with the same seeds. The served timing is the
client's `infer` call (pack, send, server mapping + step, reply, unpack); the frame is built
outside the timer. The last stdout line is JSON: `{"inprocess_ms": …, "served_ms": …, …}`.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np

from etts.config import ConfigError
from etts.registry import RegistryError


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="etts bench serve", description=__doc__.splitlines()[0])
    p.add_argument("config", nargs="?", default="tabletop", help="YAML file or bundled config (default tabletop)")
    p.add_argument("--arm", help="arm to serve (default: the last)")
    p.add_argument("--episodes", type=int, default=3)
    p.add_argument("--max-steps", type=int, default=None, help="steps per episode (default: the task's limit)")
    p.add_argument("--embodiment", help="observation preset (default: from the env type)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    return p


def _stats(ms: list[float]) -> tuple[float, float]:
    a = np.asarray(ms)
    return float(a.mean()), float(np.median(a))


def run(args: argparse.Namespace) -> dict[str, object]:
    """Runs the benchmark; returns the JSON summary."""
    from openpi_client.websocket_client_policy import WebsocketClientPolicy

    from etts.serve.build import build_server, default_mapping
    from etts.serve.mapping import to_frame
    from etts.serve.server import ServerOptions, ServerThread
    from etts.spec.build import build_policy
    from etts.spec.plan import episode_seeds, load_plan, select_arm

    plan = load_plan(args.config, args.overrides)
    arm, cfg = select_arm(plan, args.arm, args.config)
    mapping = default_mapping(cfg, args.embodiment)
    local = build_policy(cfg)
    env = cfg.env.build()
    inproc: list[float] = []
    served: list[float] = []
    identical, nbytes = True, 0
    with ServerThread(build_server(cfg, arm, mapping, ServerOptions(port=0))) as th:
        client = WebsocketClientPolicy(th.url)
        spec = env.tasks()[0]
        for ep in range(args.episodes):
            env_seed, pol_seed = episode_seeds(cfg.seed, 0, ep)
            obs = env.reset(spec.name, ep, env_seed)
            local.reset(pol_seed)
            client.infer({"__ctrl__": "reset", "seed": pol_seed})
            for _ in range(args.max_steps or spec.max_steps):
                frame = to_frame(obs, mapping)
                t0 = time.perf_counter()
                rec = local.step(obs)
                t1 = time.perf_counter()
                reply = client.infer(frame)
                t2 = time.perf_counter()
                inproc.append((t1 - t0) * 1e3)
                served.append((t2 - t1) * 1e3)
                action = np.asarray(reply["actions"])[0]
                identical = identical and bool(np.array_equal(action, np.asarray(rec.decision.action).reshape(-1)))
                nbytes = max(nbytes, len(client._packer.pack(frame)))
                res = env.step(action)
                obs = res.observation
                if res.done:
                    break
    env.close()
    (i_mean, i_p50), (s_mean, s_p50) = _stats(inproc), _stats(served)
    return {
        "config": cfg.name, "arm": arm, "calls": len(inproc), "identical_actions": identical,
        "frame_bytes": nbytes, "inprocess_p50_ms": round(i_p50, 4), "served_p50_ms": round(s_p50, 4),
        "overhead_ms": round(s_mean - i_mean, 4), "overhead_p50_ms": round(s_p50 - i_p50, 4),
        "inprocess_ms": round(i_mean, 4), "served_ms": round(s_mean, 4),
    }


def main(argv: list[str]) -> int:
    """Entry point of `etts bench serve`."""
    args = _parser().parse_args(argv)
    try:
        out = run(args)
    except (ConfigError, RegistryError, ValueError) as e:
        print(f"etts bench serve: error: {e}", file=sys.stderr)
        return 2
    print(json.dumps(out))
    return 0
