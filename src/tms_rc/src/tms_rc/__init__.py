"""Robot controllers of ROS-TMS (individual layer): SmartPal V and KXP."""
