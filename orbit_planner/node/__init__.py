"""The planner node's ROS-free parts: its worker thread and decisions on plain values."""
