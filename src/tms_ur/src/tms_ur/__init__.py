"""User request of ROS-TMS: command-line and plain-text task requests."""
