<?xml version="1.0" encoding="UTF-8" ?>
<!-- Fast DDS profile that `vistracker run` and `vistracker node` point
     FASTRTPS_DEFAULT_PROFILES_FILE at (unless you set it): a 64 MB shared-memory segment,
     so full-resolution images cross processes on one machine without drops (the default
     512 KB segment holds less than one 640x480 RGB image), and UDP for other machines. -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>vistracker_shm</transport_id>
      <type>SHM</type>
      <segment_size>67108864</segment_size>
    </transport_descriptor>
    <transport_descriptor>
      <transport_id>vistracker_udp</transport_id>
      <type>UDPv4</type>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="vistracker" is_default_profile="true">
    <rtps>
      <userTransports>
        <transport_id>vistracker_shm</transport_id>
        <transport_id>vistracker_udp</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
    </rtps>
  </participant>
</profiles>
