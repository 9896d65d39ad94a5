"""Full ``ros2msg`` definitions and type hashes from the installed ``.msg`` files.

rosbag2 stores a message type's schema as its ``.msg`` text followed by every
type it depends on, each after a line of 80 ``=`` and ``MSG: pkg/Type``. The
files are found under ``<prefix>/share/<pkg>/msg/`` for each prefix in
``AMENT_PREFIX_PATH`` (the venv prefix when that is not set, as with the
PyPI wheels). Knows nothing about orbits.
"""
from __future__ import annotations

import functools
import importlib
import json
import logging
import os
import sys
from pathlib import Path

__all__ = ['message_definition', 'type_hash', 'message_class', 'find_interface_file',
           'MessageDefinitionError', 'strip_comment', 'dependencies']

_PRIMITIVES = {'bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8', 'int16', 'uint16',
               'int32', 'uint32', 'int64', 'uint64', 'string', 'wstring'}
_SEPARATOR = '=' * 80
_log = logging.getLogger(__name__)


class MessageDefinitionError(LookupError):
    """A message type whose definition is not installed."""


def _prefixes() -> list[Path]:
    env = os.environ.get('AMENT_PREFIX_PATH', '')
    out = [Path(p) for p in env.split(os.pathsep) if p]
    if Path(sys.prefix) not in out:
        out.append(Path(sys.prefix))
    return out


def _split(type_name: str) -> tuple[str, str]:
    """'nav_msgs/msg/Odometry' or 'nav_msgs/Odometry' → ('nav_msgs', 'Odometry')."""
    parts = type_name.split('/')
    if len(parts) == 3 and parts[1] == 'msg':
        return parts[0], parts[2]
    if len(parts) == 2:
        return parts[0], parts[1]
    raise MessageDefinitionError(f'{type_name!r} is not a message type name (pkg/msg/Type)')


def find_interface_file(type_name: str, suffix: str = '.msg') -> Path:
    pkg, name = _split(type_name)
    for prefix in _prefixes():
        path = prefix / 'share' / pkg / 'msg' / f'{name}{suffix}'
        if path.is_file():
            return path
    raise MessageDefinitionError(f'no {pkg}/msg/{name}{suffix} under '
                                 f'{", ".join(str(p) for p in _prefixes())}/share')


def strip_comment(line: str) -> str:
    """A .msg line without its comment: a '#' inside a quoted string value is kept."""
    quote = None
    escaped = False
    for i, c in enumerate(line):
        if escaped:
            escaped = False
        elif c == '\\' and quote:
            escaped = True
        elif quote:
            if c == quote:
                quote = None
        elif c in '"\'':
            quote = c
        elif c == '#':
            return line[:i]
    return line


def _field_types(text: str, pkg: str) -> list[str]:
    """Complex field types ('pkg/Type') used by a .msg text, in order of appearance."""
    out = []
    for raw in text.splitlines():
        line = strip_comment(raw).strip()
        if not line:
            continue
        ftype = line.split()[0]
        if '=' in line.split(None, 1)[-1] and ftype.split('<')[0] in _PRIMITIVES:
            continue                                   # a constant
        base = ftype.split('[')[0].split('<=')[0]
        if base in _PRIMITIVES:
            continue
        if base == 'Header':
            base = 'std_msgs/Header'
        out.append(base if '/' in base else f'{pkg}/{base}')
    return out


@functools.lru_cache(maxsize=None)
def message_definition(type_name: str) -> str:
    """The concatenated definition rosbag2 writes as the MCAP schema for ``type_name``."""
    pkg, name = _split(type_name)
    root = find_interface_file(type_name).read_text()
    parts = [root.rstrip('\n')]
    seen: set[str] = set()
    queue = _field_types(root, pkg)
    while queue:
        dep = queue.pop(0)
        if dep in seen:
            continue
        seen.add(dep)
        dep_pkg, _ = _split(dep)
        text = find_interface_file(dep).read_text()
        parts.append(f'{_SEPARATOR}\nMSG: {dep}\n{text.rstrip(chr(10))}')
        queue.extend(_field_types(text, dep_pkg))
    return '\n'.join(parts) + '\n'


def dependencies(type_name: str) -> list[str]:
    """Every type 'pkg/Type' the definition of ``type_name`` refers to, in schema order."""
    text = message_definition(type_name)
    return [line[len('MSG: '):] for line in text.splitlines() if line.startswith('MSG: ')]


@functools.lru_cache(maxsize=None)
def type_hash(type_name: str) -> str:
    """The RIHS01 type hash from the installed type description (.json), or '' if absent
    (a damaged .json is logged as a warning, once per type, and counts as absent)."""
    pkg, name = _split(type_name)
    try:
        path = find_interface_file(type_name, '.json')
    except MessageDefinitionError:
        return ''                                      # no type description installed
    try:
        data = json.loads(path.read_text())
    except ValueError as exc:                          # not JSON, or not UTF-8
        _log.warning('%s: the installed type description %s is not valid JSON (%s); no '
                     'type hash is recorded for it', type_name, path, exc)
        return ''
    for entry in data.get('type_hashes', []):
        if entry.get('type_name') == f'{pkg}/msg/{name}':
            return entry.get('hash_string', '')
    return ''


@functools.lru_cache(maxsize=None)
def message_class(type_name: str):
    """The Python message class for 'pkg/msg/Type'."""
    pkg, name = _split(type_name)
    try:
        return getattr(importlib.import_module(f'{pkg}.msg'), name)
    except (ImportError, AttributeError):
        raise MessageDefinitionError(f'message type {pkg}/msg/{name} is not installed') from None
