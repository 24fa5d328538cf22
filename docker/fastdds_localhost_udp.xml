<?xml version="1.0" encoding="UTF-8"?>
<!--
  Fast DDS profile of the stack's containers (FASTRTPS_DEFAULT_PROFILES_FILE).

  Every container runs in the host's network namespace but in its own IPC namespace, with its own
  /dev/shm. Fast DDS's default shared-memory transport would then discover peers over UDP and try to
  hand them data through segments they cannot see: discovery works, data never arrives. This
  profile therefore replaces the built-in transports with UDPv4 alone, on the loopback interface.
  Why not share IPC and /dev/shm instead: that would join every container's memory namespace with
  the host's (and each other's), which the per-node isolation is meant to prevent; the stack's
  messages are small (trajectories, object lists), and loopback UDP carries them well within a
  cycle. Data sharing (zero copy) is off for the same reason.
-->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>hplan_udp_loopback</transport_id>
        <type>UDPv4</type>
        <interfaceWhiteList>
          <address>127.0.0.1</address>
        </interfaceWhiteList>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="hplan_participant" is_default_profile="true">
      <rtps>
        <userTransports>
          <transport_id>hplan_udp_loopback</transport_id>
        </userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
      </rtps>
    </participant>
    <data_writer profile_name="hplan_writer" is_default_profile="true">
      <qos><data_sharing><kind>OFF</kind></data_sharing></qos>
    </data_writer>
    <data_reader profile_name="hplan_reader" is_default_profile="true">
      <qos><data_sharing><kind>OFF</kind></data_sharing></qos>
    </data_reader>
  </profiles>
</dds>
