<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Copyright 2026 The NV Thermometry Suite Authors. Licensed under the Apache License 2.0.

  Fast DDS participant profile of the suite's recorder and backends (nv_bridge.discovery):
  the participant announces itself every 0.1 s instead of Fast DDS's 3 s. With localhost
  discovery (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST: unicast to the local ports, no
  multicast) a new participant - a one-shot `ros2 topic pub`, a script - learns of an existing
  one at that one's next announcement, so a publisher living one second was matched by the
  recorder only half of the time (bench/README.md, (m2)). Everything else is Fast DDS's
  default. A FASTRTPS_DEFAULT_PROFILES_FILE of the user's replaces this file.
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <participant profile_name="nv_suite_fast_announcements" is_default_profile="true">
    <rtps>
      <builtin>
        <discovery_config>
          <leaseAnnouncement>
            <sec>0</sec>
            <nanosec>100000000</nanosec>
          </leaseAnnouncement>
        </discovery_config>
      </builtin>
    </rtps>
  </participant>
</profiles>
