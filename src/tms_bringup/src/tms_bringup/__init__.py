"""Bringup of ROS-TMS: launch files and a Python bringup."""
