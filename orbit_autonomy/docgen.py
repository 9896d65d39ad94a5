"""Generated documentation pages: the CLI reference and the parameter tables (pure, no rclpy).

``python -m orbit_autonomy.docgen`` rewrites the generated block of each page below from the
code (the argparse parsers of ``orbit_autonomy.cli``, the parameter tables the nodes declare
from); ``--check`` only reports a stale page (exit 1). ``test/test_docs.py`` and
``test/test_parameters.py`` check that each page holds exactly this output.
"""
from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path

from orbit_autonomy.markdown import markdown_escape

__all__ = ['ROOT', 'PAGES', 'cli_reference', 'generated_block', 'replace_block', 'main']

ROOT = Path(__file__).resolve().parent.parent
BEGIN = '<!-- generated:begin (python -m orbit_autonomy.docgen) -->\n'
END = '<!-- generated:end -->\n'


def _value(action: argparse.Action) -> str:
    if action.nargs == 0:
        return '—'
    if action.choices:
        return ' \\| '.join(f'`{c}`' for c in action.choices)
    name = action.metavar or (action.dest.upper() if action.option_strings else action.dest)
    many = ' …' if action.nargs in ('+', '*') else ''
    return f'`{name}`{many}'


def _default(action: argparse.Action) -> str:
    if action.nargs == 0 or action.default is None or action.default == argparse.SUPPRESS:
        return '—'
    return f'`{action.default}`'


def _options_table(parser: argparse.ArgumentParser) -> list[str]:
    # argparse has no public API for its actions; reading them is what sphinx-argparse does.
    fmt = argparse.HelpFormatter(parser.prog)
    rows = ['| option | value | default | description |', '|---|---|---|---|']
    for action in parser._actions:
        if isinstance(action, argparse._HelpAction):
            continue
        names = ', '.join(f'`{o}`' for o in action.option_strings) or f'`{action.dest}`'
        text = fmt._expand_help(action) if action.help else ''
        rows.append(f'| {names} | {_value(action)} | {_default(action)} | '
                    f'{markdown_escape(text) or "—"} |')
    return rows


def cli_reference() -> str:
    """One section per verb of ``orbit_autonomy``: what it does and a table of its options."""
    from orbit_autonomy.cli import _build_parser
    parser = _build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    helps = {a.dest: a.help for a in sub._choices_actions}
    out = []
    for verb, p in sub.choices.items():
        out += [f'## `orbit_autonomy {verb}`', '', markdown_escape(helps.get(verb) or ''), '']
        out += _options_table(p) + ['']
    return '\n'.join(out)


def _parameter_tables() -> str:
    from orbit_autonomy.params import parameter_tables
    return parameter_tables()


#: page (relative to the repository) → the function that generates its block.
PAGES = {'docs/reference/cli.md': cli_reference,
         'docs/reference/parameters.md': _parameter_tables}


def generated_block(text: str) -> str | None:
    """The generated part of a page (between the markers), or None if it has none."""
    m = re.search(re.escape(BEGIN) + r'(.*?)' + re.escape(END), text, re.S)
    return m.group(1) if m else None


def replace_block(text: str, block: str) -> str:
    """The page with its generated part replaced by ``block``; ValueError without markers."""
    if generated_block(text) is None:
        raise ValueError('the page has no generated:begin/end markers')
    start = text.index(BEGIN) + len(BEGIN)
    return text[:start] + block + text[text.index(END, start):]


def main(argv: list[str] | None = None) -> int:
    """Rewrite (or, with ``--check``, check) every generated page; exit 1 if one is stale."""
    ap = argparse.ArgumentParser(prog='python -m orbit_autonomy.docgen',
                                 description=__doc__.splitlines()[0])
    ap.add_argument('--check', action='store_true', help='only report stale pages')
    args = ap.parse_args(argv)
    stale = []
    for rel, make in PAGES.items():
        path = ROOT / rel
        text = path.read_text()
        new = replace_block(text, make())
        if new != text:
            stale.append(rel)
            if not args.check:
                path.write_text(new)
    for rel in stale:
        print(f'{rel}: {"stale" if args.check else "rewritten"}', file=sys.stderr)
    return 1 if stale and args.check else 0


if __name__ == '__main__':
    sys.exit(main())
