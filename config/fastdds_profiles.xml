<?xml version="1.0" encoding="UTF-8"?>
<!--
  Fast DDS profiles of truss-fuzzy-fl (scripts/env.sh sets FASTRTPS_DEFAULT_PROFILES_FILE to
  this file unless it is already set; on a full ROS 2 install, export it yourself).

  Two changes to the defaults, nothing else (the ROS QoS of each topic still comes from the
  nodes, which rmw_fastrtps applies over this profile; the discovery range still comes from
  ROS_AUTOMATIC_DISCOVERY_RANGE):

  - Every data writer sends a heartbeat every 50 ms instead of every 3 s. A reliable reader
    acknowledges samples in answer to a heartbeat, so this is what bounds wait_for_all_acked:
    a plant that ends its run itself waits for the acknowledgment of its last states before
    it exits (ack_timeout, 1 s), and the controller's safe command after a fault (0.25 s).
    With the 3 s default neither wait could ever be answered in time, and a lost sample was
    only repaired on the next heartbeat.
  - A participant (one process) announces itself every second and is dropped 4 s after its
    last announcement, instead of every 3 s and after 20 s. A killed process cannot say
    goodbye: until its lease ends, its readers stay matched and never acknowledge, so a
    reliable KEEP_ALL writer's history fills with what they did not take. A lockstep plant
    whose controller was killed stood still for 16 s once its history was full (waiting
    for a reader that was gone; a realtime publisher, which does not wait, would drop
    instead, for every reader alike). With the 4 s lease that ends 4 s after the kill, and
    `ros2 node list` forgets the node as soon. A live process announces four times per
    lease, so a stall of up to 3 s does not drop it.
-->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <participant profile_name="truss_default_participant" is_default_profile="true">
      <rtps>
        <builtin>
          <discovery_config>
            <leaseDuration>
              <sec>4</sec>
              <nanosec>0</nanosec>
            </leaseDuration>
            <leaseAnnouncement>
              <sec>1</sec>
              <nanosec>0</nanosec>
            </leaseAnnouncement>
          </discovery_config>
        </builtin>
      </rtps>
    </participant>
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
