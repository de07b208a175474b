<?xml version="1.0" encoding="UTF-8"?>
<!--
  Fast DDS profiles of truss-fuzzy-fl (scripts/env.sh sets FASTRTPS_DEFAULT_PROFILES_FILE to
  this file unless it is already set; on a full ROS 2 install, export it yourself).

  One change to the defaults: every data writer sends a heartbeat every 50 ms instead of
  every 3 s. A reliable reader acknowledges samples in answer to a heartbeat, so this is what
  bounds wait_for_all_acked: a plant that ends its run itself waits for the acknowledgment of
  its last states before it exits (ack_timeout, 1 s), and the controller's safe command after
  a fault (0.25 s). With the 3 s default neither wait could ever be answered in time, and a
  lost sample was only repaired on the next heartbeat. The ROS QoS of each topic still comes
  from the nodes (rmw_fastrtps applies it over this profile); discovery is not touched.
-->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <data_writer profile_name="truss_default_writer" is_default_profile="true">
      <times>
        <heartbeatPeriod>
          <sec>0</sec>
          <nanosec>50000000</nanosec>
        </heartbeatPeriod>
      </times>
    </data_writer>
  </profiles>
</dds>
