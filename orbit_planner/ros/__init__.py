"""ROS 2 adapters of the planner: the planner node and its fleet link (rclpy)."""
