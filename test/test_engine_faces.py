"""The engine through the faces (issue #18): campaign and reproduce take --thrust-n."""
import json
import math

import pytest

from orbit_autonomy import cli
from orbit_autonomy.campaign import RESULTS_NAME, read_results

TINY = ['--no-j2', '--generations', '10', '--pop-size', '12', '--polish-rounds', '1',
        '--replan-generations', '2', '--workers', '0', '--no-progress', '--no-plots']


def _campaign(tmp_path, thrust):
    out = tmp_path / f'c{thrust}'
    code = cli.main(['campaign', '--spacecraft', 'sat2', '--runs', '1', '--out', str(out),
                     '--thrust-n', thrust, *TINY])
    assert code == 0
    header, rows = read_results(out / RESULTS_NAME)
    return header, rows


def test_campaign_thrust_reaches_the_truth_its_planner_and_the_header(tmp_path):
    header, rows = _campaign(tmp_path, '100')
    assert [sc['propulsion']['thrust_n'] for sc in header['campaign']['fleet']] == [100.0]
    (row,) = rows
    # 100 N from ~400 kg: a slot's burn gives ~290 m/s; the planner's levels are capped to
    # it, so nothing is refused for its length, and every burn fits its 1200 s window.
    assert row['refused_burns'] == 0, row
    assert 0.0 < row['burn_s_max'] <= 1200.0 and row['burn_s_total'] > row['burn_s_max']
    assert math.isfinite(row['finite_burn_loss_mps'])


def test_campaign_thrust_inf_flies_impulses(tmp_path):
    _, (row,) = _campaign(tmp_path, 'inf')
    assert row['burn_s_total'] == 0.0 and row['finite_burn_loss_mps'] == 0.0


@pytest.mark.parametrize('value', ['0', '-5', 'nan', 'lots'])
def test_a_bad_thrust_is_one_sentence_and_exit_2(tmp_path, capsys, value):
    for verb in (['campaign', '--out', str(tmp_path / 'x'), *TINY], ['reproduce']):
        with pytest.raises(SystemExit) as info:
            cli.main([*verb, '--thrust-n', value])
        err = capsys.readouterr().err
        assert info.value.code == 2 and '--thrust-n' in err and 'Traceback' not in err, err
    assert not (tmp_path / 'x').exists()


def test_reproduce_with_an_engine_plans_for_it_and_flies_the_plan_with_finite_burns(capsys):
    code = cli.main(['reproduce', '--profile', 'fuel', '--thrust-n', '100', '--seeds', '1',
                     '--orbits', 'sat2', '--goals', 'polar_circular', '--generations', '30',
                     '--json'])
    assert code == 0
    (run,) = json.loads(capsys.readouterr().out)['runs']
    assert run['finite_fitness'] is not None and run['finite_fitness'] < 0.05, run
    code = cli.main(['reproduce', '--profile', 'fuel', '--seeds', '1', '--orbits', 'sat2',
                     '--goals', 'polar_circular', '--generations', '30', '--json'])
    (run,) = json.loads(capsys.readouterr().out)['runs']
    assert run['finite_fitness'] is None          # no engine given: impulses, as the paper


def test_reproduce_paper_profile_stays_impulsive(capsys):
    assert cli.main(['reproduce', '--thrust-n', '100']) == 2
    assert "the paper's model is impulsive" in capsys.readouterr().err
