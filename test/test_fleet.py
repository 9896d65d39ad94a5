"""Fleet negotiation, pure core: assignment, agreement, optimality, loss, silence, late joiners."""
import math

import numpy as np
import pytest
from scipy.optimize import linear_sum_assignment

from orbit_planner.fleet.constellation import (BUNDLED_CONSTELLATION, CONSTELLATION_FLEET,
                                         Constellation, cost_row_kms)
from orbit_planner.fleet.assignment import UNASSIGNED, proposal_hash, solve_assignment
from orbit_planner.fleet.negotiation import CLOSED, FleetMember, FleetMessage
from orbit_planner.fleet.offline import SimulatedBus, negotiate_offline

CFG = BUNDLED_CONSTELLATION.key()


def bundled_rows() -> dict[str, np.ndarray]:
    return {s.name: cost_row_kms(BUNDLED_CONSTELLATION, *s.state_km(),
                                 s.propulsion.dv_capacity_kms()) for s in CONSTELLATION_FLEET}


def scipy_total(c: np.ndarray) -> float:
    r, k = linear_sum_assignment(c)
    return float(c[r, k].sum())


def make_bus(rows: dict, *, loss=0.0, seed=0, **kw) -> SimulatedBus:
    bus = SimulatedBus(loss=loss, rng=np.random.default_rng(seed) if loss else None)
    for n, row in rows.items():
        bus.add(FleetMember(n, CFG, row, rows, 0.0, **kw))
    return bus


def agreed(bus: SimulatedBus) -> set:
    return {(m.agreement.members, m.agreement.assignment, m.agreement.proposal)
            for m in bus.live()}


# --------------------------------------------------------------------------- the design

def test_walker_raans_star_and_delta():
    star = Constellation(4, 'star', raan0_deg=10.0)
    delta = Constellation(3, 'delta', raan0_deg=300.0)
    assert star.raans_deg() == pytest.approx([10.0, 55.0, 100.0, 145.0])
    assert delta.raans_deg() == pytest.approx([300.0, 60.0, 180.0])
    g = star.goal_for(2)
    assert dict(g.targets) == {'i_deg': 90.0, 'raan_deg': 100.0, 'e': 0.0}
    assert 'a_km' in Constellation(2, a_km=20000.0).goal_for(0).targets
    assert star.key() != Constellation(4, 'star', raan0_deg=10.5).key()


def test_plane_goal_weighs_inclination_and_the_key_sees_the_weight():
    # weight_i 1.25: a circular orbit in plane 0 but 0.46° off in inclination scores
    # 1.25 · 0.46° in rad = 0.010036, just over the 0.01 tolerance (the docstring's reason).
    from orbit_sim.dynamics import Elements
    from orbit_sim.goals import fitness
    g = BUNDLED_CONSTELLATION.goal_for(0)
    el = Elements(np.array([20000.0]), np.array([0.0]), np.array([np.radians(90.46)]),
                  np.array([0.0]), np.array([0.0]), np.array([0.0]))
    assert float(fitness(g, el)[0]) == pytest.approx(0.010036, abs=1e-6)
    # Two designs that differ only in that weight are different designs.
    assert Constellation(4).key() != Constellation(4, weight_i=1.0).key()


def test_a_plane_is_reachable_only_with_the_margin_in_the_tank():
    # Circular polar orbit at 8000 km, RAAN 0: star-4 plane 1 (RAAN 45°) is a 45° turn of a
    # circular orbit, 2 v sin(22.5°) = 5.4025 km/s with v = sqrt(μ/8000 km); plane 0 is free.
    from orbit_sim.dynamics import MU_EARTH_KM3_S2, state_from_elements
    r, v = state_from_elements(8000.0, 0.0, np.pi / 2, 0.0, 0.0, 0.3)
    turn = 2 * math.sqrt(MU_EARTH_KM3_S2 / 8000.0) * math.sin(math.radians(22.5))
    assert turn == pytest.approx(5.4025, abs=1e-4)
    # 1.2x the Δv in the tank: short of the 1.5x margin, unreachable; 1.6x: reachable.
    short = cost_row_kms(BUNDLED_CONSTELLATION, r, v, 1.2 * turn)
    enough = cost_row_kms(BUNDLED_CONSTELLATION, r, v, 1.6 * turn)
    assert short[0] == pytest.approx(0.0, abs=1e-9) and math.isinf(short[1])
    assert enough[1] == pytest.approx(turn, rel=1e-9)


@pytest.mark.parametrize('kw, word', [({'n_planes': 0}, 'planes'), ({'n_planes': 2.5}, 'planes'),
                                      ({'n_planes': 3, 'pattern': 'ring'}, 'pattern'),
                                      ({'n_planes': 3, 'i_deg': 200.0}, 'i_deg'),
                                      ({'n_planes': 3, 'a_km': -1.0}, 'a_km'),
                                      ({'n_planes': 3, 'raan0_deg': math.inf}, 'raan0_deg')])
def test_bad_design_is_one_sentence(kw, word):
    with pytest.raises(ValueError, match=word):
        Constellation(**kw)


def test_bundled_costs_reachable_and_unreachable():
    """Each bundled spacecraft reaches its two neighbouring planes, not the other two."""
    c = np.array(list(bundled_rows().values()))
    # Measured: [[1.588 1.395 inf inf] [2.107 1.311 inf inf] [inf inf 1.538 1.743]
    #            [inf inf 1.752 1.294]] km/s.
    assert np.isfinite(c).sum(axis=1).tolist() == [2, 2, 2, 2]
    assert np.nanmax(np.where(np.isfinite(c), c, np.nan)) == pytest.approx(2.107, abs=0.01)
    # The far planes cost more than the tank allows (with the 1.5 margin): >= 3.5 km/s.
    raw = np.array([cost_row_kms(BUNDLED_CONSTELLATION, *s.state_km(), math.inf)
                    for s in CONSTELLATION_FLEET])
    assert raw[~np.isfinite(c)].min() > 3.4


# --------------------------------------------------------------------------- the assignment

@pytest.mark.parametrize('n', range(2, 13))
def test_solver_matches_scipy_on_random_matrices(n):
    rng = np.random.default_rng(n)
    for _ in range(20):
        m = int(rng.integers(max(1, n - 2), n + 3))        # square and rectangular
        c = rng.uniform(0.2, 3.0, (m, n))
        plan, total = solve_assignment(c)
        assert total == pytest.approx(scipy_total(c), rel=1e-12, abs=1e-12)
        taken = [k for k in plan if k != UNASSIGNED]
        assert len(taken) == len(set(taken)) == min(m, n)
        assert sum(c[i, k] for i, k in enumerate(plan) if k != UNASSIGNED) == \
            pytest.approx(total, rel=1e-12)


def test_unreachable_never_assigned_while_a_reachable_assignment_exists():
    rng = np.random.default_rng(7)
    for _ in range(50):
        c = rng.uniform(0.5, 2.5, (6, 6))
        c[rng.random((6, 6)) < 0.4] = math.inf
        r, k = linear_sum_assignment(np.where(np.isfinite(c), c, 1e9))
        full = bool(np.all(np.isfinite(c[r, k])))
        plan, total = solve_assignment(c)
        if full:        # scipy accepts inf as forbidden when a finite assignment exists
            assert UNASSIGNED not in plan
            assert total == pytest.approx(scipy_total(c), rel=1e-12)
        # Never an infinite pair; as many reachable pairs as the best assignment has.
        assert all(math.isfinite(c[i, p]) for i, p in enumerate(plan) if p != UNASSIGNED)
        assert sum(p != UNASSIGNED for p in plan) == int(np.isfinite(c[r, k]).sum())


def test_a_spacecraft_that_reaches_nothing_is_unassigned():
    c = np.array([[1.0, 2.0], [math.inf, math.inf], [2.0, 0.5]])
    assert solve_assignment(c) == ((0, UNASSIGNED, 1), 1.5)


def test_bad_cost_matrix_is_one_sentence():
    with pytest.raises(ValueError, match='NaN or negative'):
        solve_assignment([[1.0, math.nan]])
    with pytest.raises(ValueError, match='spacecraft, targets'):
        solve_assignment([])


# --------------------------------------------------------------------------- the protocol

def test_bundled_fleet_agrees_on_the_centralised_optimum():
    rows = bundled_rows()
    bus = make_bus(rows)
    t = bus.run(0.0, 10.0)
    assert all(m.closed for m in bus.live())
    assert len(agreed(bus)) == 1                            # agreement
    ag = bus.members['node1'].agreement
    c = np.array(list(rows.values()))
    assert ag.total_cost_kms == pytest.approx(scipy_total(c), rel=1e-12)   # optimality
    assert ag.assignment == (0, 1, 2, 3)                   # measured: 5.730 km/s
    assert ag.total_cost_kms == pytest.approx(5.730, abs=0.002)
    # Greedy choice in name order would give node1 its cheapest plane (1) and cost more.
    assert int(np.argmin(c[0])) == 1
    assert t <= 0.15        # measured 0.10 s: two exchanges of 50 ms on a lossless bus


@pytest.mark.parametrize('n', range(2, 13))
def test_random_fleets_agree_on_the_optimum(n):
    rng = np.random.default_rng(100 + n)
    rows = {f'sc{j:02d}': rng.uniform(0.1, 3.0, n) for j in range(n)}
    ags, stats = negotiate_offline(rows, CFG)
    assert len({(a.assignment, a.proposal) for a in ags.values()}) == 1
    total = next(iter(ags.values())).total_cost_kms
    assert total == pytest.approx(scipy_total(np.array(list(rows.values()))), rel=1e-12)
    assert stats['messages'] >= 2 * n


@pytest.mark.parametrize('n', [4, 12])
def test_agreement_under_30_percent_loss_within_a_bound(n):
    rng = np.random.default_rng(n)
    rows = {f'sc{j:02d}': rng.uniform(0.1, 3.0, n) for j in range(n)}
    opt = scipy_total(np.array(list(rows.values())))
    times = []
    for seed in range(10):
        bus = make_bus(rows, loss=0.3, seed=seed)
        t = bus.run(0.0, 10.0)
        assert all(m.closed for m in bus.live()), f'seed {seed}: not closed by 10 s'
        assert len(agreed(bus)) == 1, f'seed {seed}: members disagree'
        assert bus.members['sc00'].agreement.total_cost_kms == pytest.approx(opt, rel=1e-12)
        assert bus.dropped > 0
        times.append(t)
    # Measured: n=4 worst 0.60 s, n=12 worst 1.05 s of simulated time (period 0.2 s).
    assert max(times) <= 2.0


def test_loss_rate_is_the_hook_setting():
    rows = bundled_rows()
    bus = make_bus(rows, loss=0.3, seed=1)
    bus.run(0.0, 5.0, until=lambda: False)
    deliveries = len(bus.log) * 3          # each message to the three others
    assert bus.dropped / deliveries == pytest.approx(0.3, abs=0.05)


def test_a_silent_member_is_dropped_after_the_join_timeout():
    rows = bundled_rows()
    bus = make_bus(rows)
    bus.kill('node3')                        # never sends anything
    t = bus.run(0.0, 20.0)
    live = bus.live()
    assert all(m.closed for m in live) and len(agreed(bus)) == 1
    # Closed just after join_timeout_s = 5 s (measured 5.05 s), not before.
    assert 5.0 < t <= 5.3
    ag = live[0].agreement
    assert ag.members == ('node1', 'node2', 'node4')
    c = np.array([rows[n] for n in ag.members])
    assert ag.total_cost_kms == pytest.approx(scipy_total(c), rel=1e-12)
    # The vacant plane stays vacant (plane 2: node4 keeps plane 3, no re-spread).
    assert sorted(ag.assignment) == [0, 1, 3]
    assert live[0].dropped(t) == ('node3',)
    assert all(m.left_out() == ('node3',) for m in live)


def test_a_member_dying_mid_negotiation_is_dropped_after_the_heartbeat_timeout():
    rows = bundled_rows()
    bus = make_bus(rows)
    bus.step(0.0)                            # everyone's first heartbeat is in flight
    bus.kill('node2')                        # node2 dies: heard once, then silent
    bus.step(0.05)
    assert not any(m.closed for m in bus.live())   # node2's row is in every view
    t = bus.run(0.1, 20.0)
    assert all(m.closed for m in bus.live()) and len(agreed(bus)) == 1
    # Heard at 0.05 s, dropped once 2 s (heartbeat_timeout_s) passed: measured 2.10 s.
    assert 2.05 <= t <= 2.3
    ag = bus.members['node1'].agreement
    assert ag.members == ('node1', 'node3', 'node4')
    # node1 takes its cheaper plane 1, which node2 had; plane 0 stays vacant.
    assert ag.assignment == (1, 2, 3)


def test_a_late_joiner_does_not_reopen_a_closed_negotiation():
    rows = bundled_rows()
    bus = make_bus(rows)
    t = bus.run(0.0, 10.0)
    before = agreed(bus)
    late_row = np.array([0.1, 0.1, 0.1, 0.1])     # cheaper than anyone: would win a reopen
    late = FleetMember('node5', CFG, late_row, rows, t)
    bus.add(late)
    others = [m for n, m in bus.members.items() if n != 'node5']
    bus.run(t + 0.05, t + 3.0,
            until=lambda: late.closed and all('node5' in m.late_joiners for m in others))
    assert late.closed and late.agreement.adopted
    assert late.agreement.target_of('node5') == UNASSIGNED
    assert agreed(bus) == before                  # the others did not change
    assert all('node5' in m.late_joiners for m in others)


def test_another_design_is_rejected_not_merged():
    rows = bundled_rows()
    a = FleetMember('node1', CFG, rows['node1'], ['node2'], 0.0)
    other = FleetMessage('node2', 0.0, 1, 'ffffffffffff', 'collect', tuple(rows['node2']),
                         ('node2',), 'x')
    a.receive(other, 0.01)
    assert 'node2' not in a.peers and 'another constellation design' in a.rejected[0]


def test_bad_messages_are_values_errors_with_one_sentence():
    with pytest.raises(ValueError, match='bad cost row'):
        FleetMessage('a', 0.0, 1, CFG, 'collect', (math.nan,), ('a',), '')
    with pytest.raises(ValueError, match='phase'):
        FleetMessage('a', 0.0, 1, CFG, 'maybe', (1.0,), ('a',), '')
    with pytest.raises(ValueError, match='targets for'):
        FleetMessage('a', 0.0, 1, CFG, CLOSED, (1.0,), ('a', 'b'), 'h', (0,))


def test_proposal_hash_sees_one_ulp():
    row = [1.0, 2.0]
    h = proposal_hash(CFG, ['a'], [row])
    assert h != proposal_hash(CFG, ['a'], [[1.0, np.nextafter(2.0, 3.0)]])
    assert h != proposal_hash(CFG, ['b'], [row])
    assert h == proposal_hash(CFG, ['a'], [[1.0, 2.0]])


def test_a_member_restarted_after_agreement_recovers_its_plane():
    rows = bundled_rows()
    bus = make_bus(rows)
    t = bus.run(0.0, 10.0)
    before = agreed(bus)
    bus.kill('node2')
    again = FleetMember('node2', CFG, rows['node2'], rows, t + 1.0)   # the planner restarts
    bus.members['node2'] = again
    bus.dead.discard('node2')
    bus.run(t + 1.0, t + 4.0, until=lambda: again.closed)
    assert again.agreement.adopted and again.agreement.target_of('node2') == 1
    assert agreed(bus) == before
    assert not any('node2' in m.late_joiners for m in bus.live())


def test_a_closed_member_repeats_its_result_every_closed_period():
    # After closing, each member broadcasts its closed result every closed_period_s (1 s),
    # not every heartbeat period (0.2 s): over 10 s of simulated time, 10 messages each.
    bus = make_bus(bundled_rows())
    t = bus.run(0.0, 10.0)
    n_before = len(bus.log)
    bus.run(t + bus.dt_s, t + 10.0, until=lambda: False)
    after = bus.log[n_before:]
    assert all(m.phase == CLOSED for m in after)
    per_member = [sum(m.sender == n for m in after) for n in bus.members]
    assert all(9 <= k <= 11 for k in per_member), per_member


def test_a_cost_row_of_another_length_is_rejected_not_merged():
    # A member negotiating 4 planes hears one sending 3 costs: a different design, rejected
    # with one sentence; the sender never enters its view (its matrix would be ragged).
    m = FleetMember('a', CFG, [1.0, 2.0, 3.0, 4.0], ['a', 'b'], 0.0)
    msg = FleetMessage('b', 0.1, 1, CFG, 'collect', (1.0, 2.0, 3.0), ('b',), 'h')
    assert m.receive(msg, 0.1) == []
    assert m.rejected == ['b sent 3 costs for 4 targets'] and 'b' not in m.peers
    assert m.members(0.1) == ('a',)


def test_a_member_not_yet_heard_is_pending_until_the_join_timeout_then_dropped():
    # Expected 'b', never heard: pending (holding the negotiation open) for the 5 s join
    # timeout, dropped after it; never both.
    m = FleetMember('a', CFG, [1.0, 2.0], ['a', 'b'], 0.0)
    assert m.pending(4.9) == ('b',) and m.dropped(4.9) == ()
    assert m.pending(5.1) == () and m.dropped(5.1) == ('b',)


def test_a_deaf_member_keeps_its_view_instead_of_closing_alone():
    """Review of the twelve-planner demo: a planner whose executor stalled heard no one for
    over the heartbeat timeout, dropped all eleven and closed alone on a slot another had.
    Hearing no one at all, a member judges silence at its last message (up to
    deaf_timeout_s), so it holds; past that it is alone."""
    from orbit_planner.fleet.negotiation import COLLECT, FleetMessage
    m = FleetMember('a', 'cfg', [1.0, 2.0], ('a', 'b', 'c'), 0.0)
    for t in (0.1, 0.5, 1.0):
        for peer in ('b', 'c'):
            m.receive(FleetMessage(peer, t, 1, 'cfg', COLLECT, (2.0, 1.0), ('a', 'b', 'c'),
                                   'theirs'), t)
    assert m.tick(6.0) and not m.closed           # deaf for 5 s > 2 s: the view is kept
    assert m.members(6.0) == ('a', 'b', 'c') and m.dropped(6.0) == ()
    m.tick(31.5)                                  # past deaf_timeout_s (30 s): alone
    assert m.closed and m.agreement.members == ('a',)
    # While the others are heard, a silent one is dropped after the heartbeat timeout.
    n = FleetMember('a', 'cfg', [1.0, 2.0], ('a', 'b', 'c'), 0.0)
    for t in np.arange(0.1, 4.0, 0.2):
        n.receive(FleetMessage('b', t, 1, 'cfg', COLLECT, (2.0, 1.0), ('a', 'b'), 'x'), t)
        if t < 1.0:
            n.receive(FleetMessage('c', t, 1, 'cfg', COLLECT, (2.0, 1.0), ('a', 'b', 'c'),
                                   'x'), t)
    assert n.members(3.95) == ('a', 'b') and n.dropped(3.95) == ('c',)
