"""ROS 2 adapters of the simulator, and the plumbing every node of the project shares.

Everything under a ``ros/`` folder imports rclpy; everything outside one does not
(test/test_layers.py checks both).
"""
