"""Onboard navigation: an orbit-determination filter on GNSS fixes, with the engine's thrust
scale as a state (``filter``), and the per-spacecraft navigator that feeds it fixes and
burns and reports its estimate (``navigator``); ``ros/`` holds the ``orbit_nav`` node. Uses
``orbit_sim`` only; the planner reads its estimate through a topic, or the ROS-free closed
loop's call, and never imports it."""
