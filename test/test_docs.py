"""The docs site builds with no warning, its links resolve, the generated pages are current."""
import importlib.util
import re
import subprocess
import sys
import time
from pathlib import Path

import pytest

from orbit_autonomy.docgen import cli_reference, generated_block

ROOT = Path(__file__).resolve().parent.parent
DOCS = ROOT / 'docs'
MARKDOWN = [ROOT / 'README.md'] + sorted(p for p in DOCS.rglob('*.md') if '_build' not in p.parts)
#: Pages a reader comes for (issue #22); each must be in the built site.
PAGES = ['index', 'tutorial/first-mission', 'howto/run-nodes', 'howto/change-goal',
         'howto/constellation', 'howto/campaign-dask', 'howto/record-replay', 'howto/foxglove',
         'reference/parameters', 'reference/topics', 'reference/cli', 'reference/files',
         'reference/api/index', 'reference/api/orbit_sim', 'reference/api/orbit_planner',
         'reference/api/orbit_autonomy', 'explanation/ga', 'explanation/encodings',
         'explanation/spacecraft', 'explanation/time-model', 'explanation/safety',
         'explanation/fleet', 'explanation/architecture', 'results/reproduce',
         'results/campaigns', 'results/constellation', 'results/speed', 'changelog']


@pytest.fixture(scope='module')
def site(tmp_path_factory):
    """The site built as ``make docs`` builds it: -W (warnings are errors), -n (nitpicky)."""
    for module in ('sphinx', 'myst_parser'):
        if importlib.util.find_spec(module) is None:
            pytest.fail(f"{module} is not installed: pip install -e '.[docs]' (make venv does)")
    out = tmp_path_factory.mktemp('site')
    t0 = time.monotonic()
    run = subprocess.run([sys.executable, '-m', 'sphinx', '-W', '--keep-going', '-n', '-q',
                          '-b', 'html', '-d', str(out / 'doctrees'), str(DOCS), str(out / 'html')],
                         capture_output=True, text=True, timeout=600, cwd=ROOT)
    return run, out / 'html', time.monotonic() - t0


def test_the_site_builds_with_no_warning(site):
    run, html, wall_s = site
    assert run.returncode == 0, f'sphinx-build -W failed:\n{run.stderr[-6000:]}'
    missing = [p for p in PAGES if not (html / f'{p}.html').is_file()]
    assert not missing, f'pages missing from the site: {missing}'
    print(f'docs built in {wall_s:.1f} s')


def test_the_api_reference_holds_every_core_module_and_no_adapter(site):
    """Walked from the tree: every ROS-free public module is documented, no ros/ module is."""
    run, html, _ = site
    assert run.returncode == 0
    for pkg in ('orbit_sim', 'orbit_planner', 'orbit_nav', 'orbit_autonomy'):
        text = (html / 'reference' / 'api' / f'{pkg}.html').read_text()
        documented = set(re.findall(rf'id="module-({pkg}[\w.]*)"', text))
        expected = set()
        for path in (ROOT / pkg).rglob('*.py'):
            rel = path.relative_to(ROOT).with_suffix('')
            parts = rel.parts[:-1] if rel.name == '__init__' else rel.parts
            if 'ros' not in parts and not any(p.startswith('_') for p in parts):
                expected.add('.'.join(parts))
        assert documented == expected, (pkg, expected ^ documented)
    text = (html / 'reference' / 'api' / 'orbit_sim.html').read_text()
    assert 'id="orbit_sim.dynamics.propagate_kepler"' in text      # members, not only titles


_FENCE = re.compile(r'^(```|~~~).*?^\1', re.S | re.M)
_LINK = re.compile(r'!?\[[^\]]*\]\(([^)\s]+)(?:\s+"[^"]*")?\)|^\[[^\]]+\]:\s*(\S+)', re.M)


def _links(path: Path) -> list[str]:
    text = _FENCE.sub('', path.read_text())
    text = re.sub(r'`[^`\n]*`', '', text)                   # inline code is not a link
    return [a or b for a, b in _LINK.findall(text)]


def _gfm_slug(heading: str) -> str:
    """GitHub's anchor for a heading: lower case, punctuation dropped, spaces to hyphens."""
    text = re.sub(r'[`*_]', '', heading.strip().lower())
    return re.sub(r'[^\w\- ]', '', text).replace(' ', '-')


def _anchors(path: Path) -> set[str]:
    text = _FENCE.sub('', path.read_text())
    return {_gfm_slug(m) for m in re.findall(r'^#{1,6}\s+(.+?)\s*$', text, re.M)}


@pytest.mark.parametrize('page', MARKDOWN, ids=lambda p: str(p.relative_to(ROOT)))
def test_every_relative_link_resolves(page):
    """A link to a file that does not exist, or (from the README) to a missing heading, fails.

    Anchors inside docs/ are MyST's, checked by the -W build; the README is read on GitHub,
    whose heading anchors are checked here.
    """
    bad = []
    for target in _links(page):
        if re.match(r'[a-z][a-z0-9+.-]*:', target):          # http:, https:, mailto:
            continue
        path, _, anchor = target.partition('#')
        dest = (page.parent / path).resolve() if path else page
        if not dest.exists():
            bad.append(f'{target} (no such file)')
        elif page.name == 'README.md' and anchor and dest.suffix == '.md' \
                and anchor not in _anchors(dest):
            bad.append(f'{target} (no such heading)')
    assert not bad, f'{page.relative_to(ROOT)}: broken links: {bad}'


def test_the_link_checker_sees_links():
    """The checks above are not vacuous: the README and the tutorial link somewhere."""
    assert len(_links(ROOT / 'README.md')) >= 10
    assert 'howto/foxglove.md' in ' '.join(_links(DOCS / 'tutorial' / 'first-mission.md'))


def test_the_cli_page_is_generated_from_the_parsers():
    block = generated_block((DOCS / 'reference' / 'cli.md').read_text())
    assert block is not None, 'docs/reference/cli.md lacks its generated block'
    assert block == cli_reference(), 'CLI page differs: run python -m orbit_autonomy.docgen'
    for verb in ('demo', 'reproduce', 'tradeoff', 'campaign', 'bench', 'info', 'plot'):
        assert f'## `orbit_autonomy {verb}`' in block


def test_the_readme_is_one_page_with_the_two_commands():
    text = (ROOT / 'README.md').read_text()
    assert len(text.splitlines()) <= 250
    head = '\n'.join(text.splitlines()[:40])
    assert 'make demo' in head and 'make test' in head


def test_the_topic_table_names_every_topic_with_its_qos():
    """docs/reference/topics.md against orbit_sim.topics and the QoS profiles in interface.py."""
    from rclpy.qos import DurabilityPolicy, ReliabilityPolicy

    from orbit_sim import topics
    from orbit_sim.ros import interface
    text = (DOCS / 'reference' / 'topics.md').read_text()
    rows = {m.group(1): m.group(2) for m in
            re.finditer(r'^\| `(/[^`]+)` \| `[^`]+` \| `(\w+_QOS)`[^|]*\|', text, re.M)}
    names = {topics.CLOCK_TOPIC, topics.DIAGNOSTICS_TOPIC, topics.MISSION_TOPIC,
             topics.ORBITS_TOPIC, topics.FLEET_TOPIC, topics.state_topic('<sc>'),
             topics.elements_topic('<sc>'), topics.plan_topic('<sc>'),
             topics.command_topic('<sc>'), topics.gnss_fix_topic('<sc>'),
             topics.gnss_velocity_topic('<sc>'), topics.odometry_topic('<sc>'),
             topics.calibration_topic('<sc>')}
    assert set(rows) == names, set(rows) ^ names
    readme = set(re.findall(r'^\| `(/[^`]+)` \|', (ROOT / 'README.md').read_text(), re.M))
    assert readme == names, f'README topic table: {readme ^ names}'
    for qos_name in sorted(set(rows.values())):
        qos = getattr(interface, qos_name)
        line = re.search(rf'`{qos_name}`: ([^|]+)\|', text).group(1)
        reliable = qos.reliability == ReliabilityPolicy.RELIABLE
        assert ('reliable' in line) == reliable and ('best effort' in line) != reliable, line
        latched = qos.durability == DurabilityPolicy.TRANSIENT_LOCAL
        assert ('transient local' in line) == latched, line
        assert re.search(rf'(depth|keep last) {qos.depth}\b', line), (qos_name, qos.depth, line)


def test_docgen_check_passes_on_the_tree_and_replace_keeps_the_hand_written_text(capsys):
    from orbit_autonomy.docgen import BEGIN, END, main, replace_block
    assert main(['--check']) == 0, capsys.readouterr().err
    page = f'# Title\n\nintro\n\n{BEGIN}old\n{END}\nafter\n'
    assert replace_block(page, 'new\n') == f'# Title\n\nintro\n\n{BEGIN}new\n{END}\nafter\n'
    with pytest.raises(ValueError):
        replace_block('# no markers\n', 'x')
