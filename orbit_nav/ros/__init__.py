"""The ``orbit_nav`` node (rclpy): the ROS adapter of ``orbit_nav.navigator``."""
