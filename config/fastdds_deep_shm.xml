<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS 2.x profile for lsn_ros nodes and their sensor drivers on one host: the
  shared-memory transport with room for a 1 s stall of a 1 kHz event stream.

  With the default shared-memory transport (port queue 512 descriptors, 0.5 MiB segment)
  a receiving process that does not run for 1 s (a busy robot computer) loses about half
  of the 1000 packets sent meanwhile, before its node can take them. Use it in the
  driver's and the nodes' environment:

      export FASTRTPS_DEFAULT_PROFILES_FILE=/path/to/lsn_ros/config/fastdds_deep_shm.xml

  (Fast DDS 2.14, rmw_fastrtps_cpp of Jazzy; Fast DDS 3 reads FASTDDS_DEFAULT_PROFILES_FILE.)
  UDPv4 stays enabled for other hosts; keep ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST for
  loopback-only graphs.
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>lsn_ros_shm</transport_id>
      <type>SHM</type>
      <!-- the writer's sample buffers: 1 s of 1 ms packets of up to ~16 KiB -->
      <segment_size>16777216</segment_size>
      <!-- samples waiting for a reader that does not run: > 1 s at 1 kHz x 2 fingers -->
      <port_queue_capacity>8192</port_queue_capacity>
    </transport_descriptor>
    <transport_descriptor>
      <transport_id>lsn_ros_udp4</transport_id>
      <type>UDPv4</type>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="lsn_ros_deep_shm" is_default_profile="true">
    <rtps>
      <userTransports>
        <transport_id>lsn_ros_shm</transport_id>
        <transport_id>lsn_ros_udp4</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
    </rtps>
  </participant>
</profiles>
