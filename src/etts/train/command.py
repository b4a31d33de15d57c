"""The command line of the trainers: one `etts.config` dataclass per command (`etts.command`),
and the trainer's resolved config saved next to what it trains.

`parse_command` and its helpers live in `etts.command` (every command uses them) and are
re-exported here. The trainer writes the resolved config next to what it trains
(`save_config`), and `load_config` reads it back to the same dataclass.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, TypeVar

from etts.command import build_parser, parse_command, resolve_command
from etts.config import parse, safe_load, to_dict

__all__ = ["CONFIG_FILE", "build_parser", "load_config", "parse_command", "resolve_command", "save_config"]

C = TypeVar("C")

CONFIG_FILE = "train_config.yaml"


def save_config(cfg: Any, folder: str | Path, name: str = CONFIG_FILE) -> Path:
    """Writes the resolved `cfg` as YAML to `folder/name`; returns the path."""
    import yaml

    path = Path(folder) / name
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(yaml.safe_dump(to_dict(cfg), sort_keys=False))
    return path


def load_config(cls: type[C], path: str | Path) -> C:
    """A config saved by `save_config`, validated into `cls` (a folder: its `train_config.yaml`)."""
    p = Path(path)
    p = p / CONFIG_FILE if p.is_dir() else p
    return parse(cls, safe_load(p.read_text()))
