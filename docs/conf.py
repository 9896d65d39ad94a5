"""Sphinx configuration of the orbit_autonomy documentation (MyST Markdown pages).

Build: ``make docs`` (into docs/_build/html); ``test/test_docs.py`` builds it with warnings
as errors.
"""
from __future__ import annotations

import pathlib
import re
import sys

HERE = pathlib.Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(ROOT))              # the packages, when not installed
sys.path.insert(0, str(HERE / '_ext'))     # api_modules

project = 'orbit_autonomy'
author = 'orbit_autonomy developers'
copyright = '2026, orbit_autonomy developers'
#: One version: package.xml's (setup.py carries the same; CHANGELOG.rst heads with it).
release = re.search(r'<version>([^<]+)</version>', (ROOT / 'package.xml').read_text()).group(1)
version = release

extensions = ['myst_parser', 'sphinx.ext.autodoc', 'api_modules']
source_suffix = {'.rst': 'restructuredtext', '.md': 'markdown'}
root_doc = 'index'
exclude_patterns = ['_build', '_ext', 'Thumbs.db', '.DS_Store']

# MyST: anchors for headings down to ### so that [text](page.md#a-heading) links resolve
# (and a wrong anchor is a warning, hence a failed build).
myst_heading_anchors = 3
myst_enable_extensions = ['colon_fence']

# Every reference must resolve. Cross-references into other projects (numpy, the standard
# library, rclpy) cannot: there is no intersphinx inventory offline, so those, and only
# those, are ignored; a reference to one of our own packages that does not resolve fails.
nitpicky = True
nitpick_ignore_regex = [(r'py:.*', r'(?!(orbit_sim|orbit_planner|orbit_autonomy)\b).*')]

# API reference of the ROS-free cores (docs/reference/api/*.rst, the api-modules directive):
# what each module defines, in source order; members re-exported from another module are
# documented where they are defined.
autodoc_default_options = {'members': True, 'ignore-module-all': True}
autodoc_member_order = 'bysource'
autodoc_typehints = 'signature'

html_theme = 'alabaster'
html_title = f'orbit_autonomy {release}'
html_static_path: list[str] = []
