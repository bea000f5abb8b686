"""Sensing system of ROS-TMS: VICON, odometry and the intelligent cabinet into the DB."""
