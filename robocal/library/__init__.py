"""Built-in robots, shipped as robot files (`robocal/library/robots/*.json`).

| name | convention | numbers from |
|---|---|---|
| `puma560_mcpc` | MCPC | seed 000 Table 1 |
| `puma560_dh` | DH | Corke's standard-DH frames with Craig's lengths |
| `rs010n` | MDH (β on joint 2) | seed 002 Table I |
| `ur5`, `ur10` | MDH (β on joints 2, 3) | Universal Robots' published DH tables |
| `wam` | DH (7 joints) | Barrett's published DH table; base and tool fitted to `wam_grid_215`'s nominal positions |

Each file's `source` says where its numbers come from; `load_robot` also accepts a path to
any robot file (`robocal.io.robot_file`).
"""

from __future__ import annotations

import json
import os
from importlib import resources
from pathlib import Path

from ..io.robot_file import read_robot_file, robot_from_dict
from ..robot import Robot

__all__ = ["builtin_robot_names", "load_robot"]

_ROBOTS = "robots"


def builtin_robot_names() -> tuple[str, ...]:
    """Names of the built-in robots, sorted (e.g. 'puma560_mcpc', 'rs010n', 'ur5')."""
    folder = resources.files(__name__) / _ROBOTS
    return tuple(sorted(p.name[: -len(".json")] for p in folder.iterdir() if p.name.endswith(".json")))


def load_robot(name_or_path: str | os.PathLike[str]) -> Robot:
    """A built-in robot by name (case-insensitive) or a robot read from a file path.

    Raises:
        ValueError: neither a built-in name nor an existing file; the message lists the built-ins.
    """
    key = str(name_or_path).strip().lower()
    if key in builtin_robot_names():
        text = (resources.files(__name__) / _ROBOTS / f"{key}.json").read_text(encoding="utf-8")
        try:
            return robot_from_dict(json.loads(text))
        except ValueError as exc:  # a broken shipped file is a bug: say which one
            raise ValueError(f"built-in robot {key!r}: {exc}") from None
    path = Path(name_or_path)
    if path.is_file():
        return read_robot_file(path)
    raise ValueError(f"unknown robot {str(name_or_path)!r}: not a built-in "
                     f"({', '.join(builtin_robot_names())}) and no such file")
