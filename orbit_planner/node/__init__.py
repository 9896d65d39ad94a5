"""The planner node's ROS-free parts: its core (state and decisions, ``core``), decisions on
single values (``decisions``), its parameters (``params``) and its worker thread (``worker``)."""
