# A phased Walker delta 12/3/1 (issue #20) as a ROS 2 parameters file:
#   orbit_autonomy demo --scenario config/walker12.yaml --goal constellation --json
#   orbit_sim --ros-args --params-file config/walker12.yaml
#   orbit_planner --ros-args -r __ns:=/w01 --params-file config/walker12.yaml
# Twelve spacecraft left by three launches (A: w01-w04, B: w05-w08, C: w09-w12). Each launch's
# dispenser left its four in nearly the same orbit: 9-12 km below a*, e ~0.001, within 0.02 deg
# of each other in RAAN and i and 0.1-0.3 deg off their plane, 1.5 deg apart along it
# (u = 94-98.5, 134-138.5, 144-148.5 deg at the start). The planners negotiate on /fleet
# which (plane, slot) each flies to, then each phases to its slot.
#
# The target: Walker delta 85 deg: 12/3/1, planes at RAAN 0/120/240, four slots per plane 90
# deg apart in u, plane k+1 30 deg ahead (F = 1), a* = 7000 km, circular. Why: a* = 7000 km
# (622 km altitude, period 5829 s) is low enough for many revolutions in the horizon, which
# is what makes phasing cheap, and the slowest phasing orbit (perigee ~300 km) stays above
# the planner's 200 km floor. i = 85 deg (near-polar, as Iridium's 86.4): the planner's
# onboard model is two-body, and with the J2 truth the nodes regress by 0.63 deg over the
# day-long horizon at 85 deg, within the 2 deg bound; at 55 deg (GPS, Galileo) they would
# regress 4.1 deg, a plane change of ~0.45 km/s that no two-body planner sees coming. J2 moves
# u by ~7 deg a day at 85 deg; replanning corrects that in the plane, where it is cheap.
# u0 = 0: slot (0, 0) is at u = 0 at the mission end, which leaves each cluster between
# two slots (the longest phasing is ~135 deg, not 180).
#
# The horizon: n_slots 72 (24 h, 14.8 revolutions; 20-minute slots are 4.9 a revolution).
# Phasing by 135 deg over ~14 revolutions takes ~0.13 km/s (two burns); over the default 30
# slots (6 revolutions) it would take ~0.3 km/s.
#
# Tanks: 150 kg dry, 25 kg propellant, Isp 310 s: 0.47 km/s each, above 1.5x the costliest
# slot of the own plane (the planes of the other launches, a 120 deg turn, are unreachable).
orbit_sim:
  ros__parameters:
    spacecraft: [w01, w02, w03, w04, w05, w06, w07, w08, w09, w10, w11, w12]
    w01: {a_km: 6988.0, e: 0.0010, i_deg: 85.15, raan_deg: 0.30, argp_deg: 30.0,
          nu_deg: 64.0, dry_mass_kg: 150.0, propellant_kg: 25.0, isp_s: 310.0, thrust_n: 400.0}
    w02: {a_km: 6989.0, e: 0.0012, i_deg: 85.14, raan_deg: 0.31, argp_deg: 40.0,
          nu_deg: 55.5, dry_mass_kg: 150.0, propellant_kg: 25.0, isp_s: 310.0, thrust_n: 400.0}
    w03: {a_km: 6990.0, e: 0.0009, i_deg: 85.16, raan_deg: 0.29, argp_deg: 20.0,
          nu_deg: 77.0, dry_mass_kg: 150.0, propellant_kg: 25.0, isp_s: 310.0, thrust_n: 400.0}
    w04: {a_km: 6991.0, e: 0.0011, i_deg: 85.15, raan_deg: 0.32, argp_deg: 35.0,
          nu_deg: 63.5, dry_mass_kg: 150.0, propellant_kg: 25.0, isp_s: 310.0, thrust_n: 400.0}
    w05: {a_km: 6988.0, e: 0.0010, i_deg: 84.90, raan_deg: 119.80, argp_deg: 30.0,
          nu_deg: 104.0, dry_mass_kg: 150.0, propellant_kg: 25.0, isp_s: 310.0, thrust_n: 400.0}
    w06: {a_km: 6989.0, e: 0.0012, i_deg: 84.89, raan_deg: 119.81, argp_deg: 40.0,
          nu_deg: 95.5, dry_mass_kg: 150.0, propellant_kg: 25.0, isp_s: 310.0, thrust_n: 400.0}
    w07: {a_km: 6990.0, e: 0.0009, i_deg: 84.91, raan_deg: 119.79, argp_deg: 20.0,
          nu_deg: 117.0, dry_mass_kg: 150.0, propellant_kg: 25.0, isp_s: 310.0, thrust_n: 400.0}
    w08: {a_km: 6991.0, e: 0.0011, i_deg: 84.90, raan_deg: 119.82, argp_deg: 35.0,
          nu_deg: 103.5, dry_mass_kg: 150.0, propellant_kg: 25.0, isp_s: 310.0, thrust_n: 400.0}
    w09: {a_km: 6988.0, e: 0.0010, i_deg: 85.10, raan_deg: 240.20, argp_deg: 30.0,
          nu_deg: 114.0, dry_mass_kg: 150.0, propellant_kg: 25.0, isp_s: 310.0, thrust_n: 400.0}
    w10: {a_km: 6989.0, e: 0.0012, i_deg: 85.09, raan_deg: 240.21, argp_deg: 40.0,
          nu_deg: 105.5, dry_mass_kg: 150.0, propellant_kg: 25.0, isp_s: 310.0, thrust_n: 400.0}
    w11: {a_km: 6990.0, e: 0.0009, i_deg: 85.11, raan_deg: 240.19, argp_deg: 20.0,
          nu_deg: 127.0, dry_mass_kg: 150.0, propellant_kg: 25.0, isp_s: 310.0, thrust_n: 400.0}
    w12: {a_km: 6991.0, e: 0.0011, i_deg: 85.10, raan_deg: 240.22, argp_deg: 35.0,
          nu_deg: 113.5, dry_mass_kg: 150.0, propellant_kg: 25.0, isp_s: 310.0, thrust_n: 400.0}
    slot_s: 1200.0
    n_slots: 72
    start_time_s: 0.0
    lockstep: true
    truth_model: two_body        # or j2
# Every planner (any namespace): the constellation design.
/**/orbit_planner:
  ros__parameters:
    goal: constellation
    constellation_planes: 3
    constellation_pattern: delta  # RAAN0 + k*360/P
    constellation_raan0_deg: 0.0
    constellation_i_deg: 85.0
    constellation_a_km: 7000.0    # required with more than one slot per plane
    constellation_slots: 4        # 360/4 deg apart in u
    constellation_phasing: 1      # Walker F: plane k+1 is F*360/12 = 30 deg ahead
    constellation_u0_deg: 0.0     # u of slot (0, 0) at the mission end
