<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS (ROS 2 Jazzy's default middleware) for cameras that publish large images best effort.

  By default Fast DDS moves samples between processes of one machine through a 0.5 MB
  shared-memory segment per participant; a larger sample (640x480 rgb8 is 0.9 MB) falls back to
  fragmented UDP, and best effort loses most of them (docs/ros.md, "Large images"). This profile
  gives every participant a 16 MB segment and larger UDP socket buffers. It is the *sending*
  side's segment that counts: set it for the camera driver's process (the predictor's alone
  changes nothing):

    export FASTRTPS_DEFAULT_PROFILES_FILE=$(ros2 pkg prefix vidpred_ros)/share/vidpred_ros/config/fastdds_large_images.xml

  Fast DDS 2.14 XML profiles: https://fast-dds.docs.eprosima.com/en/v2.14.0/fastdds/xml_configuration/xml_configuration.html
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>shm_large_images</transport_id>
      <type>SHM</type>
      <segment_size>16777216</segment_size>
    </transport_descriptor>
    <transport_descriptor>
      <transport_id>udp_large_buffers</transport_id>
      <type>UDPv4</type>
      <sendBufferSize>4194304</sendBufferSize>
      <receiveBufferSize>4194304</receiveBufferSize>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="large_images" is_default_profile="true">
    <rtps>
      <userTransports>
        <transport_id>shm_large_images</transport_id>
        <transport_id>udp_large_buffers</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
    </rtps>
  </participant>
</profiles>
