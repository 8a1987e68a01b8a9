"""rtds_bringup: presets, launch files and the experiment runner."""
