<?xml version="1.0" encoding="UTF-8"?>
<!--
  Fast DDS on one host, off the network, without shared memory: what the test suite runs, and
  what a one-host bench can run (README, "Middleware"). Use it with
    ROS_AUTOMATIC_DISCOVERY_RANGE=SYSTEM_DEFAULT FASTRTPS_DEFAULT_PROFILES_FILE=<this file>
  ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST is not the same: rmw_fastrtps (Jazzy,
  rmw_fastrtps_shared_cpp/src/participant.cpp) then builds its own transports, shared memory
  included, and that transport is what stalled publish() while a participant came or went.
  This profile is that LOCALHOST setup without the shared memory: UDPv4 on 127.0.0.1 only,
  unicast discovery to the first 32 participant ports of the domain on this host, no multicast.
-->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>uwarm_udp_loopback</transport_id>
        <type>UDPv4</type>
        <interfaceWhiteList><address>127.0.0.1</address></interfaceWhiteList>
        <maxInitialPeersRange>32</maxInitialPeersRange>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="uwarm_localhost_udp" is_default_profile="true">
      <rtps>
        <useBuiltinTransports>false</useBuiltinTransports>
        <userTransports><transport_id>uwarm_udp_loopback</transport_id></userTransports>
        <builtin>
          <!-- the same discovery timing as every uwarm process (uwarm_ros/fastdds_discovery.xml) -->
          <discovery_config>
            <initialAnnouncements>
              <count>10</count>
              <period><sec>0</sec><nanosec>100000000</nanosec></period>
            </initialAnnouncements>
            <leaseAnnouncement><sec>0</sec><nanosec>500000000</nanosec></leaseAnnouncement>
          </discovery_config>
          <metatrafficUnicastLocatorList>
            <locator><udpv4><address>127.0.0.1</address></udpv4></locator>
          </metatrafficUnicastLocatorList>
          <initialPeersList>
            <locator><udpv4><address>127.0.0.1</address></udpv4></locator>
          </initialPeersList>
        </builtin>
        <defaultUnicastLocatorList>
          <locator><udpv4><address>127.0.0.1</address></udpv4></locator>
        </defaultUnicastLocatorList>
      </rtps>
    </participant>
  </profiles>
</dds>
