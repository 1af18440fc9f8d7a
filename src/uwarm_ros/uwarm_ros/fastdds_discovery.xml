<?xml version="1.0" encoding="UTF-8"?>
<!--
  Fast DDS participant defaults of every uwarm process (uwarm_ros.rosutil.MIDDLEWARE_ENV sets
  FASTRTPS_DEFAULT_PROFILES_FILE to this file unless the environment names one). Discovery
  timing only: transports, ranges and peers stay as ROS_AUTOMATIC_DISCOVERY_RANGE,
  ROS_STATIC_PEERS and FASTDDS_BUILTIN_TRANSPORTS say.
  Why: Fast DDS announces a new participant 5 times in 0.5 s, then every 3 s, and a participant
  that missed those (started a moment later, or a `uwarm arm` typed into a running graph) met
  the others only at their next 3 s announcement (docs/decisions.md, "Discovery timing").
  config/dds/localhost_udp.xml carries the same <discovery_config> (a test checks it).
-->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <participant profile_name="uwarm_discovery" is_default_profile="true">
      <rtps>
        <builtin>
          <discovery_config>
            <initialAnnouncements>
              <count>10</count>
              <period><sec>0</sec><nanosec>100000000</nanosec></period>
            </initialAnnouncements>
            <leaseAnnouncement><sec>0</sec><nanosec>500000000</nanosec></leaseAnnouncement>
          </discovery_config>
        </builtin>
      </rtps>
    </participant>
  </profiles>
</dds>
