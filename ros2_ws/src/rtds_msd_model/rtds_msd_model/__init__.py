"""rtds_msd_model: The numerical substructure: the MSD stepper of rtds_core behind ROS topics."""
