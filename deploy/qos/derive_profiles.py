#!/usr/bin/env python3
"""Derives a complete LANDMARC Fast DDS profiles file from
deploy/qos/landmarc_qos.xml: every data reader/writer profile is kept as it
is, and the two participant profiles the services select
(landmarc_participant, and landmarc_participant_udp for --transport udp) get
what a deployment adds:

  --discovery-server ADDR:PORT[,ADDR:PORT...]
      make the participant a client of Fast DDS discovery servers (server ids
      0, 1, ... in the order given, the prefixes `fastdds discovery -i N` uses)
  --security DIR --identity NAME [--security-path PATH]
      turn on DDS Security: PKI-DH authentication with DIR/NAME.cert.pem and
      DIR/NAME.key.pem, Access-Permissions with DIR/governance.smime and
      DIR/permissions.smime, AES-GCM-GMAC encryption (see deploy/security);
      the file: URIs name PATH instead of DIR (where DIR is mounted in a
      container, say)

The services then load the result as their only profiles file
(--qos-profiles FILE or FASTRTPS_DEFAULT_PROFILES_FILE), with no code change.

Usage: derive_profiles.py --base landmarc_qos.xml --out FILE [options]
"""
import argparse
import os
import sys
import xml.etree.ElementTree as ET

NS = "http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles"
PARTICIPANTS = ("landmarc_participant", "landmarc_participant_udp")


def q(tag):
    return f"{{{NS}}}{tag}"


def child(parent, tag):
    """The first child named tag, created (appended) when missing."""
    found = parent.find(q(tag))
    if found is None:
        found = ET.SubElement(parent, q(tag))
    return found


def text_element(parent, tag, text):
    e = ET.SubElement(parent, q(tag))
    e.text = text
    return e


def server_prefix(server_id):
    # Fast DDS's default discovery server GUID prefix with the id in byte 2.
    return f"44.53.{server_id:02x}.5f.45.50.52.4f.53.49.4d.41"


def add_discovery_client(rtps, servers):
    builtin = child(rtps, "builtin")
    config = child(builtin, "discovery_config")
    for old in config.findall(q("discoveryProtocol")) + config.findall(q("discoveryServersList")):
        config.remove(old)
    text_element(config, "discoveryProtocol", "CLIENT")
    lst = ET.SubElement(config, q("discoveryServersList"))
    for i, server in enumerate(servers):
        host, _, port = server.rpartition(":")
        if not host or not port.isdigit():
            sys.exit(f"derive_profiles: --discovery-server '{server}' is not ADDRESS:PORT")
        remote = ET.SubElement(lst, q("RemoteServer"), {"prefix": server_prefix(i)})
        locators = ET.SubElement(remote, q("metatrafficUnicastLocatorList"))
        udp = ET.SubElement(ET.SubElement(locators, q("locator")), q("udpv4"))
        text_element(udp, "address", host)
        text_element(udp, "port", port)


def add_security(rtps, directory, identity, mount=None):
    local = os.path.abspath(directory)
    d = mount.rstrip("/") if mount else local
    for f in ("identity_ca.cert.pem", "permissions_ca.cert.pem", f"{identity}.cert.pem",
              f"{identity}.key.pem", "governance.smime", "permissions.smime"):
        if not os.path.isfile(os.path.join(local, f)):
            sys.exit(f"derive_profiles: {os.path.join(local, f)} does not exist (run make-pki.sh)")
    props = {
        "dds.sec.auth.plugin": "builtin.PKI-DH",
        "dds.sec.auth.builtin.PKI-DH.identity_ca": f"file://{d}/identity_ca.cert.pem",
        "dds.sec.auth.builtin.PKI-DH.identity_certificate": f"file://{d}/{identity}.cert.pem",
        "dds.sec.auth.builtin.PKI-DH.private_key": f"file://{d}/{identity}.key.pem",
        "dds.sec.access.plugin": "builtin.Access-Permissions",
        "dds.sec.access.builtin.Access-Permissions.permissions_ca":
            f"file://{d}/permissions_ca.cert.pem",
        "dds.sec.access.builtin.Access-Permissions.governance": f"file://{d}/governance.smime",
        "dds.sec.access.builtin.Access-Permissions.permissions": f"file://{d}/permissions.smime",
        "dds.sec.crypto.plugin": "builtin.AES-GCM-GMAC",
    }
    policy = child(rtps, "propertiesPolicy")
    properties = child(policy, "properties")
    for name, value in props.items():
        prop = ET.SubElement(properties, q("property"))
        text_element(prop, "name", name)
        text_element(prop, "value", value)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--base", required=True, help="landmarc_qos.xml")
    ap.add_argument("--out", required=True, help="profiles file to write")
    ap.add_argument("--discovery-server", help="ADDR:PORT[,ADDR:PORT...]")
    ap.add_argument("--security", metavar="DIR", help="output folder of make-pki.sh")
    ap.add_argument("--identity", help="with --security: certificate name, e.g. gateway")
    ap.add_argument("--security-path", help="with --security: folder named in the file: URIs")
    args = ap.parse_args()
    if bool(args.security) != bool(args.identity):
        ap.error("--security and --identity go together")

    ET.register_namespace("", NS)
    parser = ET.XMLParser(target=ET.TreeBuilder(insert_comments=True))
    tree = ET.parse(args.base, parser)
    profiles = tree.getroot().find(q("profiles"))
    if profiles is None:
        sys.exit(f"derive_profiles: {args.base} has no <profiles>")
    done = set()
    for participant in profiles.findall(q("participant")):
        name = participant.get("profile_name")
        if name not in PARTICIPANTS:
            continue
        rtps = child(participant, "rtps")
        if args.discovery_server:
            add_discovery_client(rtps, args.discovery_server.split(","))
        if args.security:
            add_security(rtps, args.security, args.identity, args.security_path)
        done.add(name)
    if done != set(PARTICIPANTS):
        sys.exit(f"derive_profiles: {args.base} lacks participant profiles "
                 f"{sorted(set(PARTICIPANTS) - done)}")
    derived = ["derived from " + os.path.basename(args.base) + " by derive_profiles.py"]
    if args.discovery_server:
        derived.append("discovery-server client of " + args.discovery_server)
    if args.security:
        derived.append("DDS Security identity " + args.identity)
    tree.getroot().insert(0, ET.Comment(" " + "; ".join(derived) + " "))
    ET.indent(tree, space="  ")
    tmp = args.out + ".tmp"
    tree.write(tmp, encoding="UTF-8", xml_declaration=True)
    os.replace(tmp, args.out)


if __name__ == "__main__":
    main()
