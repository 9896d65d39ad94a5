"""The demo's node parameters: what the simulator and each planner are started with.

``orbit_autonomy demo`` composes the same node classes users run separately; these build
their ``parameter_overrides`` from the command line and a ``--scenario`` file: the
simulator's settings (every orbit_sim parameter of the file), seed and errors, every
planner's encoding, goal, budget and execution errors, and each spacecraft's tank and engine.
"""
from __future__ import annotations

from rclpy.parameter import Parameter

from orbit_autonomy import fleet_mission as fm
from orbit_sim.parameters import SIM_PARAMS

__all__ = ['EXEC_ERROR', 'flown_mission', 'check_flown_mission', 'sim_node_parameters',
           'exec_error_parameters', 'planner_node_parameters', 'engine_parameters',
           'with_thrust', 'craft_planner_parameters', 'navigation_parameters']


#: ``--exec-error``: 2 % of |Δv| and 1° of pointing (1σ).
EXEC_ERROR = {'exec_error_magnitude': 0.02, 'exec_error_pointing_deg': 1.0}


def flown_mission(mission: dict | None, *, j2: bool = False, exec_error: bool = False) -> dict:
    """The simulator settings the demo flies: ``mission`` (a scenario file's orbit_sim
    settings, ``orbit_autonomy.campaign.args.sim_settings``), ``--j2`` and ``--exec-error``
    over them."""
    return {**(mission or {}), **({'truth_model': 'j2'} if j2 else {}),
            **(EXEC_ERROR if exec_error else {})}


def check_flown_mission(mission: dict, goal: str, fleet: bool, navigation: str = 'truth'
                        ) -> None:
    """One sentence (ValueError) for a simulator setting the demo cannot fly: ``autostart``
    false (the demo starts the mission once its recorder listens), a ``goal`` other than
    the one the demo gives the simulator to score (``goal``; none for the fleet's), or
    ``gnss`` false with GNSS navigation (no fixes to navigate on)."""
    if mission.get('gnss') is False and navigation == 'gnss':
        raise ValueError("the scenario's orbit_sim gnss is false (no GNSS receivers), so the "
                         'demo cannot fly --navigation gnss (give --navigation truth)')
    if mission.get('autostart') is False:
        raise ValueError('the demo cannot fly autostart false: it starts the mission itself '
                         'once its recorder listens (autostart true is what it does)')
    own = mission.get('goal') or ''
    if own and own != ('' if fleet else goal):
        raise ValueError(f"the scenario's orbit_sim goal {own} disagrees with the demo's goal "
                         f'{goal} (--goal, or the last phase of the timeline), which its '
                         'simulator scores')


def sim_node_parameters(goal: str, fleet: bool, seed: int, mission: dict,
                        spacecraft: tuple | None = None) -> list[Parameter]:
    """The simulator's parameters: started by the demo (autostart false), scoring ``goal``
    (none for the fleet), flying ``spacecraft`` (None: the bundled four, or the
    constellation fleet) and every setting of ``mission`` (``flown_mission``: a key of
    ``orbit_sim.parameters.SIM_PARAMS`` each; its ``seed`` over ``seed``; the bundled
    ones otherwise)."""
    params = [] if fleet else [Parameter('goal', value=goal)]
    if fleet or spacecraft is not None:
        params += [Parameter(k, value=v) for k, v in
                   (fm.sim_parameters(spacecraft) if spacecraft is not None
                    else fm.sim_parameters()).items()]
    values = {'seed': seed, 'truth_model': 'two_body',
              **{k: v for k, v in mission.items() if k not in ('goal', 'autostart')},
              'autostart': False}
    return params + [Parameter(k, value=v) for k, v in values.items()]


def exec_error_parameters(mission: dict | None = None) -> list[Parameter]:
    """The simulator's execution errors for every planner (its engine's accuracy, for which
    it sizes the last two slots' burns): ``mission``'s (``flown_mission``), or
    ``--exec-error``'s 2 % and 1° (1σ) for None."""
    values = EXEC_ERROR if mission is None else mission
    return [Parameter(k, value=float(values[k])) for k in EXEC_ERROR if k in values]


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


def navigation_parameters(navigation: str, thrust_scale: float | None, sim_params: list,
                          mission: dict) -> list[Parameter]:
    """The simulator's navigation parameters: its GNSS receivers on for ``gnss`` (off for
    ``truth``, today's loop, unless ``mission`` says), and every spacecraft's true
    ``thrust_scale`` (None: the datasheet's)."""
    out = [] if 'gnss' in mission else [Parameter('gnss', value=navigation == 'gnss')]
    if thrust_scale is not None:
        names = next((p.value for p in sim_params if p.name == 'spacecraft'),
                     SIM_PARAMS[0].default)
        out += [Parameter(f'{n}.thrust_scale', value=float(thrust_scale)) for n in names]
    return out
