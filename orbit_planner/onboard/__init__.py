"""The onboard cycle: predict, keep or replan, command one slot ahead (``cycle``); a
mission's phases (``timeline``); the cycle's view of a finite engine (``weak_engine``); and
the ROS-free closed loop that flies cycles against the simulator's core (``closed_loop``)."""
