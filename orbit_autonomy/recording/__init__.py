"""MCAP recording in rosbag2's conventions: knows nothing about orbits, imports no rclpy."""
