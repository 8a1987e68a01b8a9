"""rtds_common: ROS 2 plumbing shared by the rtds nodes (QoS, parameters, stamps, codec, main loop)."""
