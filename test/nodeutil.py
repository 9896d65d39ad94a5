"""Shared settings and the in-process mission of the simulator/planner node tests."""
from rclpy.parameter import Parameter

from orbit_planner.ros.planner_node import PlannerNode
from orbit_sim.ros.sim_node import SimNode

from rosutil import executor_with, ros_context, spin_until

# Smaller GA budgets than the defaults keep the suite quick; the goal is the paper's < 0.1.
FAST_GA = [Parameter('generations', value=60), Parameter('replan_generations', value=15),
           Parameter('polish_rounds', value=40),
           # Lockstep missions are deterministic unless a wall-time deadline cuts a plan:
           # a plan took up to 6.8 s on the loaded machine, against the default 10 s.
           Parameter('plan_deadline_s', value=120.0)]


def P(name, value):
    return Parameter(name, value=value)


# The paper's encoding burns 5-6 km/s, more than the bundled tanks hold (1.6x the textbook
# Δv, about 2.3-3.3 km/s): with them the closed loop runs dry and misses the goal (measured
# true fitness 0.26-0.54, 13-15 refused burns each). Tests that fly the paper's profile
# give the simulator 2000 kg of propellant (8.1 km/s); the default fuel profile fits the
# bundled tanks.
BIG_TANKS = [P(f'sat{k}.propellant_kg', 2000.0) for k in range(1, 5)]
PAPER_PLANNER = [P('profile', 'paper'), P('propellant_kg', 2000.0)]


def fly(goal, sim_params=(), planner_params=(), names=None, timeout_s=240.0):
    """Run sim + one planner per spacecraft to the end; return sim core and planners."""
    with ros_context() as ctx:
        sim_over = [P('goal', goal), *sim_params]
        if names:
            sim_over.append(P('spacecraft', list(names)))
        sim = SimNode(context=ctx, parameter_overrides=sim_over)
        planners = [PlannerNode(context=ctx, namespace=f'/{n}',
                                parameter_overrides=[P('goal', goal), *FAST_GA, *planner_params])
                    for n in sim.sim.names]
        with executor_with(ctx, sim, *planners) as ex:
            assert spin_until(ex, lambda: sim.finished, timeout_s), \
                f'mission did not finish; at slot {sim.sim.next_slot}'
            return sim.sim, [{'history': p.history, 'commanded': dict(p.commanded),
                              'kept': p.cycle.kept_slots} for p in planners]
