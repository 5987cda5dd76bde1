<?xml version="1.0" encoding="UTF-8"?>
<!-- Keeps every DDS socket of robochlam on this machine: shared memory between processes,
     UDPv4 bound to 127.0.0.1 only. Selected by default (the DDS mode "loopback").
     To reach a lab network, see docs/operations.md, "Running on two computers". -->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>robochlam_shm</transport_id>
        <type>SHM</type>
      </transport_descriptor>
      <transport_descriptor>
        <transport_id>robochlam_loopback_udp</transport_id>
        <type>UDPv4</type>
        <interfaceWhiteList>
          <address>127.0.0.1</address>
        </interfaceWhiteList>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="robochlam_loopback" is_default_profile="true">
      <rtps>
        <useBuiltinTransports>false</useBuiltinTransports>
        <userTransports>
          <transport_id>robochlam_shm</transport_id>
          <transport_id>robochlam_loopback_udp</transport_id>
        </userTransports>
      </rtps>
    </participant>
  </profiles>
</dds>
