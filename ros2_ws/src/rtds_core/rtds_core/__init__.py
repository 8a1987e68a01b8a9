"""rtds_core: ROS-free physics and stability core of rtds."""
