"""`etts reasoning parse --format ecot|molmoact|er1|text FILE`: debug a model's raw reasoning output.

Prints one JSON object: `format`, `complete`, `missing` and `fields` (boxes and points as
numbers). Exits 0 for partial or malformed output too — that is what the command is for; only a
usage error (unknown format, unreadable file) exits 2.
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from etts.reasoning.base import format_names, get_format
from etts.reasoning.er1 import ER1Format


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="etts reasoning parse", description=__doc__.split("\n")[0])
    p.add_argument("--format", "-f", required=True, help=f"one of: {', '.join(format_names())}")
    p.add_argument("file", help="file with the raw model output, or - for stdin")
    p.add_argument(
        "--image-size",
        default=None,
        metavar="WxH",
        help="er1 only: size of the image the model saw (its points are converted to 256-px)",
    )
    return p


def _jsonable(v: Any) -> Any:
    if isinstance(v, dict):
        return {str(k): _jsonable(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [_jsonable(x) for x in v]
    if hasattr(v, "tolist"):
        return v.tolist()
    return v


def parse_main(argv: list[str]) -> int:
    """Entry point of `etts reasoning parse`."""
    args = _parser().parse_args(argv)
    if args.format not in format_names():
        print(f"etts reasoning parse: unknown format {args.format!r} (one of: {', '.join(format_names())})",
              file=sys.stderr)
        return 2
    try:
        if args.file == "-":
            text = sys.stdin.read()
        else:
            with open(args.file, encoding="utf-8", errors="replace") as f:
                text = f.read()
    except OSError as e:
        print(f"etts reasoning parse: cannot read {args.file}: {e.strerror}", file=sys.stderr)
        return 2
    fmt = get_format(args.format)
    if args.image_size:
        if args.format != "er1":
            print("etts reasoning parse: --image-size only applies to --format er1", file=sys.stderr)
            return 2
        try:
            w, h = (int(v) for v in args.image_size.lower().split("x"))
        except ValueError:
            print(f"etts reasoning parse: --image-size must look like 640x480, got {args.image_size!r}",
                  file=sys.stderr)
            return 2
        fmt = ER1Format(image_size=(w, h))
    r = fmt.parse(text.strip())
    out = {"format": r.format, "complete": r.complete, "missing": list(r.missing), "fields": _jsonable(r.fields)}
    print(json.dumps(out, indent=2))
    return 0
