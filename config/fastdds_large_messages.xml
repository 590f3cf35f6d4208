<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS transports for point clouds and images on one machine. The default shared-memory segment
  (512 KiB) is smaller than one HDL-64E sweep (about 2 MB), so such messages fall back to UDP fragments,
  and best-effort (sensor-data QoS) subscribers lose half of them at 10 Hz on a busy CPU. A 32 MiB
  segment carries them in shared memory. Use it for every process on the machine:

    export FASTRTPS_DEFAULT_PROFILES_FILE=$(ros2 pkg prefix epmf_ros)/share/epmf_ros/config/fastdds_large_messages.xml
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>shm_large</transport_id>
      <type>SHM</type>
      <segment_size>33554432</segment_size>
    </transport_descriptor>
    <transport_descriptor>
      <transport_id>udp</transport_id>
      <type>UDPv4</type>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="epmf_large_messages" is_default_profile="true">
    <rtps>
      <userTransports>
        <transport_id>shm_large</transport_id>
        <transport_id>udp</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
    </rtps>
  </participant>
</profiles>
