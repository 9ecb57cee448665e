<?xml version="1.0" encoding="UTF-8"?>
<!--
  mtd-ros: the Fast DDS profile every node uses unless the user brings their own
  (FASTRTPS_DEFAULT_PROFILES_FILE / FASTDDS_DEFAULT_PROFILES_FILE) or asks for
  discovery beyond the machine (ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET); see
  mtd_ros_nodes/__init__.py.

  - Transports: shared memory (the data path between processes on this machine)
    and UDPv4 bound to 127.0.0.1 only; the builtin transports (UDPv4 on every
    interface + SHM) are off. No socket is bound to another address, so nothing
    can be sent to or received from another host.
  - Discovery: unicast on 127.0.0.1 to the well-known ports of the first 32
    participants of the domain (initial peers); no multicast, which is only
    created when no unicast metatraffic locator is given.
  - Liveliness: a participant that has not announced itself for 4 s is gone
    (1 s announcements), so a killed node's publishers disappear within
    seconds (Fast DDS' default is 20 s).
  - Reliable writers: a heartbeat every 100 ms (Fast DDS' default is 3 s), so a
    writer learns within 0.1 s that its readers have every message: the
    simulator's end-of-run wait for acknowledgements took up to 3 s of every
    drive (bench/stack_overhead.py).
  - Sizes: 4 MiB SHM segments and socket buffers, so that a burst of large
    (later rejected) messages does not overflow a reader's port and stall the
    reliable stream behind it (docs/reliability.md has the measurements).
-->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>mtd_shm</transport_id>
        <type>SHM</type>
        <segment_size>4194304</segment_size>
        <port_queue_capacity>1024</port_queue_capacity>
      </transport_descriptor>
      <transport_descriptor>
        <transport_id>mtd_udp_loopback</transport_id>
        <type>UDPv4</type>
        <sendBufferSize>4194304</sendBufferSize>
        <receiveBufferSize>4194304</receiveBufferSize>
        <maxInitialPeersRange>32</maxInitialPeersRange>
        <interfaceWhiteList>
          <address>127.0.0.1</address>
        </interfaceWhiteList>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="mtd_loopback" is_default_profile="true">
      <rtps>
        <useBuiltinTransports>false</useBuiltinTransports>
        <userTransports>
          <transport_id>mtd_shm</transport_id>
          <transport_id>mtd_udp_loopback</transport_id>
        </userTransports>
        <builtin>
          <discovery_config>
            <leaseDuration>
              <sec>4</sec>
            </leaseDuration>
            <leaseAnnouncement>
              <sec>1</sec>
            </leaseAnnouncement>
          </discovery_config>
          <initialPeersList>
            <locator>
              <udpv4>
                <address>127.0.0.1</address>
              </udpv4>
            </locator>
          </initialPeersList>
          <metatrafficUnicastLocatorList>
            <locator>
              <udpv4>
                <address>127.0.0.1</address>
              </udpv4>
            </locator>
          </metatrafficUnicastLocatorList>
        </builtin>
        <defaultUnicastLocatorList>
          <locator>
            <udpv4>
              <address>127.0.0.1</address>
            </udpv4>
          </locator>
        </defaultUnicastLocatorList>
      </rtps>
    </participant>
    <data_writer profile_name="mtd_writer" is_default_profile="true">
      <times>
        <heartbeatPeriod>
          <sec>0</sec>
          <nanosec>100000000</nanosec>
        </heartbeatPeriod>
      </times>
    </data_writer>
  </profiles>
</dds>
