"""The demo's node parameters: what the simulator and each planner are started with.

``orbit_autonomy demo`` composes the same node classes users run separately; these build
their ``parameter_overrides`` from the command line: the simulator's mission, seed and
errors, every planner's encoding, goal and budget, and each spacecraft's tank and engine.
"""
from __future__ import annotations

from rclpy.parameter import Parameter

from orbit_autonomy import fleet_mission as fm
from orbit_sim.parameters import SIM_PARAMS

__all__ = ['sim_node_parameters', 'exec_error_parameters', 'planner_node_parameters',
           'engine_parameters', 'with_thrust', 'craft_planner_parameters']


def sim_node_parameters(goal: str, fleet: bool, seed: int, mission: dict, exec_error: bool,
                        spacecraft: tuple | None = None) -> list[Parameter]:
    """The simulator's parameters: started by the demo (autostart false), seeded, flying
    ``spacecraft`` (None: the bundled four, or the constellation fleet) and ``mission``'s
    settings (``slot_s``, ``n_slots``, ``truth_model``; the bundled ones otherwise)."""
    params = [] if fleet else [Parameter('goal', value=goal)]
    if fleet or spacecraft is not None:
        params += [Parameter(k, value=v) for k, v in
                   (fm.sim_parameters(spacecraft) if spacecraft is not None
                    else fm.sim_parameters()).items()]
    params += [Parameter('seed', value=seed), Parameter('autostart', value=False),
               Parameter('truth_model', value=mission.get('truth_model', 'two_body'))]
    params += [Parameter(k, value=mission[k]) for k in ('slot_s', 'n_slots') if k in mission]
    if exec_error:
        params += exec_error_parameters()
    return params


def exec_error_parameters() -> list[Parameter]:
    """``--exec-error``: 2 % and 1° (1σ), given to the simulator (the truth) and to every
    planner (its engine's accuracy, for which it sizes the last two slots' burns)."""
    return [Parameter('exec_error_magnitude', value=0.02),
            Parameter('exec_error_pointing_deg', value=1.0)]


def planner_node_parameters(goal: str, fleet: bool, *, planner: dict | None, constellation,
                            seed: int, replan: bool, generations: int | None,
                            pop_size: int | None) -> list[Parameter]:
    """Every planner's parameters: the encoding options, the goal (or the constellation
    design), the seed and the GA budget."""
    ga = [Parameter(k, value=v) for k, v in (planner or {}).items()]
    ga += [Parameter(k, value=v) for k, v in
           (fm.planner_parameters(constellation or fm.BUNDLED_CONSTELLATION) if fleet
            else {'goal': goal}).items()]
    ga += [Parameter('seed', value=seed), Parameter('replan', value=replan)]
    if generations is not None:
        ga.append(Parameter('generations', value=generations))
    if pop_size is not None:
        ga += [Parameter('pop_size', value=pop_size),
               Parameter('elite', value=max(1, pop_size // 5))]
    return ga


def engine_parameters(thrust_n: float | None, sim_params: list) -> tuple[list, list]:
    """(simulator, planner) parameters giving every spacecraft ``thrust_n`` (N); none for
    None (the bundled 400 N engines)."""
    if thrust_n is None:
        return [], []
    names = next((p.value for p in sim_params if p.name == 'spacecraft'),
                 SIM_PARAMS[0].default)
    return ([Parameter(f'{n}.thrust_n', value=float(thrust_n)) for n in names],
            [Parameter('thrust_n', value=float(thrust_n))])


def with_thrust(spacecraft: tuple, thrust_n: float) -> tuple:
    """``spacecraft`` with every engine's thrust set to ``thrust_n`` (N)."""
    from dataclasses import replace
    return tuple(replace(sc, propulsion=replace(sc.propulsion, thrust_n=float(thrust_n)))
                 for sc in spacecraft)


def craft_planner_parameters(spacecraft: tuple | None) -> dict[str, list[Parameter]]:
    """Each spacecraft's planner parameters for its own tank and engine (none for None:
    the planners default to the bundled spacecraft's)."""
    keys = ('dry_mass_kg', 'propellant_kg', 'isp_s', 'thrust_n')
    return {sc.name: [Parameter(k, value=float(getattr(sc.propulsion, k))) for k in keys]
            for sc in spacecraft or ()}
