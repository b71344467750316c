<?xml version="1.0" encoding="UTF-8"?>
<!--
  DDS Security governance of the LANDMARC data space, signed by the
  permissions CA (make-pki.sh writes governance.smime). Every participant
  must authenticate (PKI-DH) and be allowed to join; every RTPS message is
  encrypted whole (discovery and liveliness included, so they need no
  protection of their own: the separate secure discovery and liveliness
  endpoints only add key exchanges, and on a heavily loaded machine one of
  those was seen never to complete); every topic has read and write access control, signed
  submessages and encrypted payloads. Which topic each service may read or
  write is in permissions.xml.in.
-->
<dds xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance"
     xsi:noNamespaceSchemaLocation="http://www.omg.org/spec/DDS-SECURITY/20170901/omg_shared_ca_governance.xsd">
  <domain_access_rules>
    <domain_rule>
      <domains>
        <id_range><min>0</min><max>232</max></id_range>
      </domains>
      <allow_unauthenticated_participants>false</allow_unauthenticated_participants>
      <enable_join_access_control>true</enable_join_access_control>
      <discovery_protection_kind>NONE</discovery_protection_kind>
      <liveliness_protection_kind>NONE</liveliness_protection_kind>
      <rtps_protection_kind>ENCRYPT</rtps_protection_kind>
      <topic_access_rules>
        <topic_rule>
          <topic_expression>*</topic_expression>
          <enable_discovery_protection>false</enable_discovery_protection>
          <enable_liveliness_protection>false</enable_liveliness_protection>
          <enable_read_access_control>true</enable_read_access_control>
          <enable_write_access_control>true</enable_write_access_control>
          <!-- RTPS messages are already encrypted whole: sign the submessages,
               encrypt the payloads. -->
          <metadata_protection_kind>SIGN</metadata_protection_kind>
          <data_protection_kind>ENCRYPT</data_protection_kind>
        </topic_rule>
      </topic_access_rules>
    </domain_rule>
  </domain_access_rules>
</dds>
