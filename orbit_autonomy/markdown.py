"""Text for the generated Markdown pages: the escaping their table cells need.

A leaf (the standard library only) under ``orbit_autonomy.docgen`` (the CLI reference)
and ``orbit_autonomy.params`` (the parameter tables), which both write table cells.
"""
from __future__ import annotations

import re

__all__ = ['markdown_escape']


def markdown_escape(text: str, chars: str = '|*<>') -> str:
    """Text for a Markdown table cell: ``chars`` (pipes, emphasis, tag brackets) escaped
    outside `code` spans, where a backslash would show."""
    parts = text.split('`')
    pattern = r'(?<!\\)([' + re.escape(chars) + '])'
    for k in range(0, len(parts), 2):              # even parts are outside `code`
        parts[k] = re.sub(pattern, r'\\\1', parts[k])
    return '`'.join(parts)
