"""``ros2msg`` schema text with the full dependency text, as rosbag2 stores it in MCAP.

The type's own .msg text comes first, then for every type it uses (depth first, each once) a
separator line of 80 '=' and ``MSG: pkg/Type`` followed by that type's text.
"""

from __future__ import annotations

import os
import re
import sys
from functools import lru_cache
from pathlib import Path

from fts_aerial.bag.errors import BagError

__all__ = ['message_definition', 'msg_file']

_SEPARATOR = '=' * 80
_PRIMITIVES = {'bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8', 'int16', 'uint16',
               'int32', 'uint32', 'int64', 'uint64', 'string', 'wstring'}


def _split_type(type_name: str) -> tuple[str, str]:
    """'geometry_msgs/msg/Pose' or 'geometry_msgs/Pose' -> ('geometry_msgs', 'Pose')."""
    parts = type_name.split('/')
    if len(parts) == 3 and parts[1] == 'msg':
        return parts[0], parts[2]
    if len(parts) == 2:
        return parts[0], parts[1]
    raise BagError(type_name, 'not a message type name (expected pkg/msg/Type)')


def _share_dirs(package: str) -> list[Path]:
    dirs = []
    if os.environ.get('AMENT_PREFIX_PATH'):
        try:
            from ament_index_python.packages import get_package_share_directory
            dirs.append(Path(get_package_share_directory(package)))
        except Exception:  # noqa: BLE001 -- fall back to the interpreter prefix below
            pass
    # message packages installed from wheels put share/ under the interpreter prefix
    dirs.append(Path(sys.prefix) / 'share' / package)
    return dirs


def msg_file(package: str, name: str) -> Path:
    """The installed ``share/<package>/msg/<name>.msg`` (ament index, else sys.prefix)."""
    for share in _share_dirs(package):
        path = share / 'msg' / f'{name}.msg'
        if path.is_file():
            return path
    raise BagError(f'{package}/msg/{name}', 'message definition (.msg) not installed; searched '
                   + ', '.join(str(d) for d in _share_dirs(package)))


def _field_types(text: str, package: str) -> list[tuple[str, str]]:
    out = []
    for raw in text.splitlines():
        line = raw.split('#', 1)[0].strip()
        if not line:
            continue
        tokens = line.split()
        if len(tokens) < 2 or '=' in tokens[1] or (len(tokens) > 2 and tokens[2].startswith('=')):
            continue  # constant
        base = re.sub(r'\[.*\]$', '', tokens[0])
        base = re.sub(r'<=\d+$', '', base)
        if base in _PRIMITIVES:
            continue
        if base == 'Header':
            out.append(('std_msgs', 'Header'))
        elif '/' in base:
            out.append(_split_type(base))
        else:
            out.append((package, base))
    return out


@lru_cache(maxsize=None)
def message_definition(type_name: str) -> str:
    """Full ``ros2msg`` definition text of ``type_name`` (e.g. ``nav_msgs/msg/Odometry``)."""
    package, name = _split_type(type_name)
    main = msg_file(package, name).read_text()
    parts = [main.rstrip('\n')]
    seen: set[tuple[str, str]] = set()

    def visit(pkg: str, text: str) -> None:
        for dep in _field_types(text, pkg):
            if dep in seen:
                continue
            seen.add(dep)
            dep_text = msg_file(*dep).read_text()
            parts.append(f'{_SEPARATOR}\nMSG: {dep[0]}/{dep[1]}\n{dep_text.rstrip(chr(10))}')
            visit(dep[0], dep_text)

    visit(package, main)
    return '\n'.join(parts) + '\n'
