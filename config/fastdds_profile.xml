<?xml version="1.0" encoding="UTF-8"?>
<!--
  Fast DDS profile for the harness (named by FASTRTPS_DEFAULT_PROFILES_FILE in env.sh).
  The default shared-memory segment (~0.5 MB) is smaller than one 480x640 RGB frame (921,600 B),
  so images fell back to fragmented UDP with drops and ~12 ms latency. Here: a 16 MiB SHM
  segment with 4 MiB messages for same-host traffic, UDPv4 kept for discovery and for other
  hosts, and the built-in transports replaced by these two.
-->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>act_shm</transport_id>
        <type>SHM</type>
        <segment_size>16777216</segment_size>
        <maxMessageSize>4194304</maxMessageSize>
      </transport_descriptor>
      <transport_descriptor>
        <transport_id>act_udp</transport_id>
        <type>UDPv4</type>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="act_harness_participant" is_default_profile="true">
      <rtps>
        <userTransports>
          <transport_id>act_shm</transport_id>
          <transport_id>act_udp</transport_id>
        </userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
      </rtps>
    </participant>
  </profiles>
</dds>
