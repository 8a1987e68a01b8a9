<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS profile of the rtds nodes: FASTRTPS_DEFAULT_PROFILES_FILE=<install>/rtds_bringup/share/rtds_bringup/config/
  fastdds_profile.xml (rtds_experiment sets it for the nodes it starts unless it is set already; export it on each host
  for `ros2 run`). The ROS QoS of each topic (reliability, history, depth, durability) still comes from the node.

  heartbeatPeriod: a reliable writer announces what it has (and so resends what a reader missed) every 100 ms instead
  of Fast DDS's default 3 s. A reader that matches its writer a little after the writer's first samples (each DDS
  endpoint discovers its peer on its own) otherwise waits up to 3 s for them: measured here, a graph's start-up
  handshake took 3.7 s with the default and 0.11 s with this (medians; BENCHMARKS.md row 6s). At 100 ms it costs a few
  small messages per second per writer; samples lost on a real network are also resent 30x sooner.
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <data_writer profile_name="rtds_default_writer" is_default_profile="true">
    <times>
      <heartbeatPeriod><sec>0</sec><nanosec>100000000</nanosec></heartbeatPeriod>
    </times>
  </data_writer>
</profiles>
