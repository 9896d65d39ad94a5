"""Onboard planner: the paper's genetic algorithm, goal functions, and the ROS 2 planner node."""
