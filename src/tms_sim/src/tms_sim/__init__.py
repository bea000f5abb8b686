"""ROS-TMS simulator: a headless PyBullet room (ROS-free core) and its ROS bridge."""
