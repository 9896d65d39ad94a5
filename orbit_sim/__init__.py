"""Orbit simulator: pure-numpy dynamics core and the ROS 2 simulator node."""
