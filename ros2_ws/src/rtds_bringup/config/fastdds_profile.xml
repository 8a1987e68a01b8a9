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

  leaseAnnouncement: each participant announces itself every 250 ms instead of every 3 s. A participant that was
  already up when a node started (the recorder, or a node that started first) is otherwise found by the new one only at
  its next announcement, up to 3 s later: measured here, a stepped rtds_experiment run took 7.4-10.8 s with the default
  and 7.1-7.3 s with this, its nodes matching their peers 1.8 s after they were configured against 0.02 s. One small
  message per participant and peer every 250 ms; the lease (how long a silent participant is kept) is unchanged.
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <participant profile_name="rtds_default_participant" is_default_profile="true">
    <rtps>
      <builtin>
        <discovery_config>
          <leaseAnnouncement><sec>0</sec><nanosec>250000000</nanosec></leaseAnnouncement>
        </discovery_config>
      </builtin>
    </rtps>
  </participant>
  <data_writer profile_name="rtds_default_writer" is_default_profile="true">
    <times>
      <heartbeatPeriod><sec>0</sec><nanosec>100000000</nanosec></heartbeatPeriod>
    </times>
  </data_writer>
</profiles>
