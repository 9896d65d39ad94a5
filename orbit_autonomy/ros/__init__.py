"""ROS 2 faces: recorder, replay, Foxglove bridge, the one-process demo and recording plots."""
