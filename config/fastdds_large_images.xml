<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS for camera images (README, "From a camera to /tf"): a 16 MB shared-memory segment
  instead of the default 512 kB, so a frame above 512 kB (512 x 512 rgb8 is 786 kB) goes through
  shared memory whole instead of as UDP fragments, which a best-effort reader loses (measured
  by bench/real_video/large_images.py: 79-139 of 300 512 x 512 frames arrived at 30 fps with the
  defaults, 296-300 with this profile).
  UDP stays for discovery and other hosts. Every process of the chain, camera driver included:
    export FASTRTPS_DEFAULT_PROFILES_FILE=$(ros2 pkg prefix face_filter)/share/face_filter/config/fastdds_large_images.xml
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>shm_large</transport_id>
      <type>SHM</type>
      <segment_size>16777216</segment_size>
      <maxMessageSize>4194304</maxMessageSize>
    </transport_descriptor>
    <transport_descriptor>
      <transport_id>udp</transport_id>
      <type>UDPv4</type>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="face_filter_large_images" is_default_profile="true">
    <rtps>
      <userTransports>
        <transport_id>shm_large</transport_id>
        <transport_id>udp</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
    </rtps>
  </participant>
</profiles>
