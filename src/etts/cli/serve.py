"""`etts serve CONFIG [--host H] [--port P] [--api-key KEY] [--arm NAME] [--embodiment E] [--chunk H]
[--chunk-fill hold|rollout|head|auto] [--no-auto-episodes] [--idle-timeout S] [--set K=V]...`.

Bad flags, a bad config, and an address that cannot be bound (a port in use, a host not of this
machine) are one line and exit 2, before the config's models load."""

from __future__ import annotations

import argparse
import asyncio
import logging
import math
import os
import signal
import sys

from etts.config import ConfigError
from etts.registry import RegistryError
from etts.serve.access import bind_error, bind_message, port_number
from etts.serve.build import adjust_mapping, build_server, default_mapping
from etts.serve.mapping import PRESETS
from etts.serve.server import PolicyServer, ServerOptions
from etts.spec.plan import select_arm


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="etts serve", description="Serve a config's TTSPolicy over openpi's websocket protocol.")
    p.add_argument("config", help="YAML file or bundled config name")
    p.add_argument("--host", default="127.0.0.1", help="bind address (default loopback; others need an API key)")
    p.add_argument("--port", type=port_number, default=8000, help="TCP port, 0-65535 (0: any free port)")
    p.add_argument("--api-key", default=os.environ.get("ETTS_API_KEY"), help="required client key (default $ETTS_API_KEY)")
    p.add_argument("--arm", help="arm of the config to serve (default: the last one)")
    p.add_argument("--embodiment", help=f"observation keys: {', '.join(PRESETS)} or a YAML file (default: from env type)")
    p.add_argument("--chunk", type=int, help="least actions per reply (default: the embodiment's, libero 5)")
    p.add_argument("--chunk-fill", choices=["hold", "rollout", "head", "auto"],
                   help="how a per-step policy's chunk is filled (default: the embodiment's; libero auto: the policy's chunk head, else rollout)")
    p.add_argument("--no-auto-episodes", dest="auto_episodes", action="store_false",
                   help="no episode boundaries from prompt changes or state jumps (only reset frames)")
    p.add_argument("--max-message-mb", type=float, default=16.0, help="largest accepted frame, MiB")
    p.add_argument("--max-clients", type=int, default=8)
    p.add_argument("--idle-timeout", type=float, default=ServerOptions.idle_timeout, metavar="S",
                   help="close a connection that sends no request for S seconds, so idle clients cannot hold "
                        "every slot (default %(default)g; 0: never)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a config key (repeatable)")
    return p


def main(argv: list[str]) -> int:
    """Entry point of `etts serve`."""
    args = _parser().parse_args(argv)
    from etts.spec.plan import load_plan

    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(message)s")
    logging.getLogger("websockets").setLevel(logging.WARNING)  # not one line per health check
    try:
        if not (math.isfinite(args.max_message_mb) and args.max_message_mb > 0):
            raise ValueError(f"--max-message-mb must be a finite number > 0, got {args.max_message_mb}")
        options = ServerOptions(
            host=args.host, port=args.port, api_key=args.api_key or None,
            max_message_bytes=int(args.max_message_mb * 2**20), max_clients=args.max_clients,
            idle_timeout=args.idle_timeout,
        )
        options.check()
        if msg := bind_error(args.host, args.port):
            raise ValueError(msg)
        plan = load_plan(args.config, args.overrides)
        arm, cfg = select_arm(plan, args.arm, args.config)
        mapping = adjust_mapping(default_mapping(cfg, args.embodiment), args.chunk, args.auto_episodes, args.chunk_fill)
        server = build_server(cfg, arm, mapping, options)
    except (ConfigError, RegistryError, ValueError) as e:
        print(f"etts serve: error: {e}", file=sys.stderr)
        return 2
    print(f"etts serve: arm {arm!r} ({cfg.strategy.type}) on ws://{args.host}:{args.port}", file=sys.stderr)
    try:
        asyncio.run(_serve_until_signal(server))
    except OSError as e:  # taken between the check and the bind
        print(f"etts serve: error: {bind_message(args.host, args.port, e)}", file=sys.stderr)
        return 2
    finally:
        server.close()
    return 0


async def _serve_until_signal(server: PolicyServer) -> None:
    loop = asyncio.get_running_loop()
    stop = loop.create_future()

    def _stop() -> None:
        if not stop.done():
            stop.set_result(None)

    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, _stop)
    await server.serve(stop=stop)
