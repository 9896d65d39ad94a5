# The bundled constellation mission (issue #11) as a ROS 2 parameters file:
#   orbit_sim --ros-args --params-file config/constellation.yaml
#   orbit_planner --ros-args -r __ns:=/node1 --params-file config/constellation.yaml
# Four spacecraft left by two launches between the planes of a polar Walker star (RAAN 0, 45,
# 90, 135 deg). The planners negotiate on /fleet who flies to which plane, then each plans its
# own. Elements: osculating classical elements at start_time_s (km, degrees). Propulsion: the
# 150 kg bus with sat1's tank (290 kg, Isp 310 s: 3.27 km/s) and 400 N engine.
orbit_sim:
  ros__parameters:
    spacecraft: [node1, node2, node3, node4]
    node1: {a_km: 24000.0, e: 0.10, i_deg: 91.0, raan_deg: 24.0, argp_deg: 90.0, nu_deg: 120.0,
            dry_mass_kg: 150.0, propellant_kg: 290.0, isp_s: 310.0, thrust_n: 400.0}
    node2: {a_km: 18000.0, e: 0.12, i_deg: 88.0, raan_deg: 28.0, argp_deg: 270.0, nu_deg: 60.0,
            dry_mass_kg: 150.0, propellant_kg: 290.0, isp_s: 310.0, thrust_n: 400.0}
    node3: {a_km: 19000.0, e: 0.15, i_deg: 92.0, raan_deg: 111.0, argp_deg: 90.0, nu_deg: 150.0,
            dry_mass_kg: 150.0, propellant_kg: 290.0, isp_s: 310.0, thrust_n: 400.0}
    node4: {a_km: 23000.0, e: 0.10, i_deg: 89.0, raan_deg: 116.0, argp_deg: 270.0, nu_deg: 90.0,
            dry_mass_kg: 150.0, propellant_kg: 290.0, isp_s: 310.0, thrust_n: 400.0}
    slot_s: 1200.0
    n_slots: 30
    start_time_s: 0.0
    lockstep: true
    truth_model: two_body        # or j2
# Every planner (any namespace): the constellation design. The operator designs it; the
# spacecraft decide who goes where.
/**/orbit_planner:
  ros__parameters:
    goal: constellation
    constellation_planes: 4
    constellation_pattern: star  # star: RAAN0 + k*180/N; delta: RAAN0 + k*360/N
    constellation_raan0_deg: 0.0
    constellation_i_deg: 90.0
    # constellation_a_km: 20000.0  # a common semi-major axis, if wanted (unset: circularise
    #                               at apoapsis, the cheapest)
