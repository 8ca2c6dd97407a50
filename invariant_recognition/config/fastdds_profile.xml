<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS profile for the invariant_recognition processes (ROS 2 Jazzy, Fast DDS 2.x):
  the default transports (shared memory and UDPv4), with a 4 MiB shared-memory segment
  instead of the default 512 KiB.  A 640x480 image is 307 KB and a frame's edge cloud
  300-560 KB: with the default segment a few of them in flight fill it, and the messages
  that do not fit wait for the reliable protocol's repair, which came as bursts of late
  frames and dropped frames at 30 Hz (bench_nodes).  Use it with
  FASTRTPS_DEFAULT_PROFILES_FILE=<this file>; the package's launch helpers set it unless
  a profile is already set.
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>shm_4mib</transport_id>
      <type>SHM</type>
      <segment_size>4194304</segment_size>
    </transport_descriptor>
    <transport_descriptor>
      <transport_id>udpv4</transport_id>
      <type>UDPv4</type>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="invariant_recognition" is_default_profile="true">
    <rtps>
      <userTransports>
        <transport_id>shm_4mib</transport_id>
        <transport_id>udpv4</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
    </rtps>
  </participant>
</profiles>
