# The bundled four orbits flying a timeline (orbit_planner.onboard.timeline, issue #20): first
# sma_circular by slot 15, then polar_circular by slot 30.
#   orbit_autonomy demo --scenario config/timeline.yaml
#   orbit_autonomy campaign --scenario config/timeline.yaml
#   orbit_sim --ros-args --params-file config/timeline.yaml
#   orbit_planner --ros-args -r __ns:=/sat1 --params-file config/timeline.yaml
# The orbits and engines are config/mission.yaml's; the tanks are sized to 1.6x each
# spacecraft's textbook dv of the two changes in sequence (dv_ref of sma_circular from the
# initial orbit + dv_ref of polar_circular from sma_circular's ideal end orbit: 2.95, 2.00,
# 2.76, 2.55 km/s), where the bundled tanks hold one goal.
orbit_sim:
  ros__parameters:
    spacecraft: [sat1, sat2, sat3, sat4]
    sat1: {a_km: 10000.0, e: 0.12, i_deg: 70.0, raan_deg: 20.0, argp_deg: 40.0, nu_deg: 0.0,
           dry_mass_kg: 150.0, propellant_kg: 560.0, isp_s: 310.0, thrust_n: 400.0}
    sat2: {a_km: 12000.0, e: 0.20, i_deg: 75.0, raan_deg: 340.0, argp_deg: 120.0, nu_deg: 90.0,
           dry_mass_kg: 150.0, propellant_kg: 285.0, isp_s: 310.0, thrust_n: 400.0}
    sat3: {a_km: 17000.0, e: 0.25, i_deg: 66.0, raan_deg: 12.0, argp_deg: 200.0, nu_deg: 180.0,
           dry_mass_kg: 150.0, propellant_kg: 495.0, isp_s: 310.0, thrust_n: 400.0}
    sat4: {a_km: 21000.0, e: 0.15, i_deg: 110.0, raan_deg: 345.0, argp_deg: 300.0, nu_deg: 270.0,
           dry_mass_kg: 150.0, propellant_kg: 425.0, isp_s: 310.0, thrust_n: 400.0}
    slot_s: 1200.0
    n_slots: 30
    goal: polar_circular         # the simulator scores the last phase's goal on /diagnostics

/**/orbit_planner:
  ros__parameters:
    # Every spacecraft's mission; a /<name>/orbit_planner section may give its own.
    timeline: "sma_circular@15, polar_circular@30"
    # Each planner's tank is its Δv budget: the sections below match the simulator's.

/sat1/orbit_planner:
  ros__parameters: {propellant_kg: 560.0}
/sat2/orbit_planner:
  ros__parameters: {propellant_kg: 285.0}
/sat3/orbit_planner:
  ros__parameters: {propellant_kg: 495.0}
/sat4/orbit_planner:
  ros__parameters: {propellant_kg: 425.0}
