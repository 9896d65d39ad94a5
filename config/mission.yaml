# The bundled mission as a ROS 2 parameters file:
#   orbit_sim --ros-args --params-file config/mission.yaml
#   orbit_nav --ros-args -r __ns:=/sat1 --params-file config/mission.yaml
#   orbit_planner --ros-args -r __ns:=/sat1 --params-file config/mission.yaml
# Elements are osculating classical elements at start_time_s (km, degrees). Propulsion:
# dry mass and propellant at the start (kg), Isp (s), thrust (N; .inf = impulses; steering:
# inertial or vnb); a 150 kg bus with a 400 N bipropellant
# engine, tanks sized to 1.6x each spacecraft's costliest textbook goal (README).
orbit_sim:
  ros__parameters:
    spacecraft: [sat1, sat2, sat3, sat4]
    sat1: {a_km: 10000.0, e: 0.12, i_deg: 70.0, raan_deg: 20.0, argp_deg: 40.0, nu_deg: 0.0,
           dry_mass_kg: 150.0, propellant_kg: 290.0, isp_s: 310.0, thrust_n: 400.0}
    sat2: {a_km: 12000.0, e: 0.20, i_deg: 75.0, raan_deg: 340.0, argp_deg: 120.0, nu_deg: 90.0,
           dry_mass_kg: 150.0, propellant_kg: 230.0, isp_s: 310.0, thrust_n: 400.0}
    sat3: {a_km: 17000.0, e: 0.25, i_deg: 66.0, raan_deg: 12.0, argp_deg: 200.0, nu_deg: 180.0,
           dry_mass_kg: 150.0, propellant_kg: 235.0, isp_s: 310.0, thrust_n: 400.0}
    sat4: {a_km: 21000.0, e: 0.15, i_deg: 110.0, raan_deg: 345.0, argp_deg: 300.0, nu_deg: 270.0,
           dry_mass_kg: 150.0, propellant_kg: 165.0, isp_s: 310.0, thrust_n: 400.0}
    min_altitude_km: 100.0       # a spacecraft reaching this altitude is lost (entry interface)
    min_perigee_alt_km: 200.0    # an osculating perigee below this is a WARN (planner minimum)
    slot_s: 1200.0
    n_slots: 30
    start_time_s: 0.0
    state_period_s: 60.0
    lockstep: true
    lockstep_timeout_s: 30.0
    real_time_factor: 0.0
    truth_model: two_body        # or j2
    exec_error_magnitude: 0.0    # 1-sigma fraction of |dv|
    exec_error_pointing_deg: 0.0 # 1-sigma
    max_dv_mps: 1000.0
    goal: polar_circular         # only scores the truth on /diagnostics
    seed: 0                      # the execution errors' and the GNSS receivers' streams
    epoch_utc: '2026-03-20T12:00:00Z'   # UTC of start_time_s: the sidereal angle of ECEF
    gnss: true                   # each spacecraft's receiver on <sc>/gnss/fix, <sc>/gnss/velocity
    # Per spacecraft (defaults): <sc>.gnss_position_sigma_m 10, gnss_velocity_sigma_mps 0.05,
    # gnss_period_s 30, gnss_outages_s [start, end, ...], gnss_outlier_prob 0,
    # gnss_outlier_m 1000, and thrust_scale 1 (the engine's true thrust over its datasheet's,
    # which nobody tells the planner).

# One navigation node per spacecraft, in its namespace: a UKF on its GNSS fixes and commands.
/**/orbit_nav:
  ros__parameters:
    dynamics: two_body           # the filter's force model: give it the truth's (two_body | j2)
    exec_error_magnitude: 0.0    # as the planner is told
    exec_error_pointing_deg: 0.0

/**/orbit_planner:
  ros__parameters:
    goal: polar_circular         # polar_circular | sma_circular | raan_circular | custom
                                 # | constellation (see config/constellation.yaml)
    # fuel: VNB frame, 50/100/200/400 m/s along axes and diagonals, reach goal_tolerance with
    # the least dv; paper: the paper's inertial +-x/y/z at 200 m/s and the fitness alone.
    profile: fuel
    # Single settings over the profile (unset = the profile's): frame (eci | vnb),
    # dv_levels_mps ([50.0, 100.0]), directions (axes | diagonal), objective (paper | fuel),
    # goal_tolerance, pop_size, elite, generations, polish_rounds, mutation_rate.
    # Propellant: dry_mass_kg, propellant_kg, isp_s (default: the bundled spacecraft's).
    # The slot grid (mission_start_s, n_slots, slot_s) comes from orbit_sim's /mission;
    # setting it here overrides it, and a disagreement is an ERROR on /diagnostics.
    replan: true
    replan_generations: 40
    min_perigee_alt_km: 200.0
    # The engine's 1-sigma execution errors, as orbit_sim's (0 = none assumed): the planner
    # sizes the last two slots' burns, whose errors it never measures, for them.
    exec_error_magnitude: 0.0
    exec_error_pointing_deg: 0.0
    plan_deadline_s: 10.0
    command_margin_s: 300.0      # sim s; only when the simulator clock does not hold
    seed: 0
    navigation: gnss             # plan from orbit_nav's odometry/filtered (truth: /<sc>/state)
    calibrate_engine: true       # and fly the thrust scale it estimates
