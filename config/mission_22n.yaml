# The bundled mission with a common small-satellite thruster (22 N) instead of the 400 N
# engine, as a ROS 2 parameters file (README, "A 22 N engine"):
#   orbit_autonomy demo --scenario config/mission_22n.yaml
#   orbit_sim --ros-args --params-file config/mission_22n.yaml
#   orbit_planner --ros-args -r __ns:=/sat1 --params-file config/mission_22n.yaml
# A weak engine must spread each maneuver over the orbit, where about half of its Δv turns the
# plane or circularises (orbit_planner/engine.py): the goal then costs about twice its
# textbook Δv, more than the bundled tanks (1.6 x textbook) hold, and far more than the bundled
# 30 slots. So every tank holds 450 kg (4.21 km/s, 2.07-3.03 x the textbook Δv of
# polar_circular) and the mission has the 94 slots the planners' start-up WARN asks for at
# 22 N from 600 kg (sat1: 94, sat2: 66, sat3: 82, sat4: 65).
orbit_sim:
  ros__parameters:
    spacecraft: [sat1, sat2, sat3, sat4]
    sat1: {a_km: 10000.0, e: 0.12, i_deg: 70.0, raan_deg: 20.0, argp_deg: 40.0, nu_deg: 0.0,
           dry_mass_kg: 150.0, propellant_kg: 450.0, isp_s: 310.0, thrust_n: 22.0}
    sat2: {a_km: 12000.0, e: 0.20, i_deg: 75.0, raan_deg: 340.0, argp_deg: 120.0, nu_deg: 90.0,
           dry_mass_kg: 150.0, propellant_kg: 450.0, isp_s: 310.0, thrust_n: 22.0}
    sat3: {a_km: 17000.0, e: 0.25, i_deg: 66.0, raan_deg: 12.0, argp_deg: 200.0, nu_deg: 180.0,
           dry_mass_kg: 150.0, propellant_kg: 450.0, isp_s: 310.0, thrust_n: 22.0}
    sat4: {a_km: 21000.0, e: 0.15, i_deg: 110.0, raan_deg: 345.0, argp_deg: 300.0, nu_deg: 270.0,
           dry_mass_kg: 150.0, propellant_kg: 450.0, isp_s: 310.0, thrust_n: 22.0}
    slot_s: 1200.0
    n_slots: 94
    truth_model: two_body
    goal: polar_circular

/**/orbit_planner:
  ros__parameters:
    goal: polar_circular
    profile: fuel
    # Every spacecraft has the same tank and engine here, so one section fits them all.
    dry_mass_kg: 150.0
    propellant_kg: 450.0
    isp_s: 310.0
    thrust_n: 22.0
