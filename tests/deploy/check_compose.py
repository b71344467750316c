#!/usr/bin/env python3
"""Validates every compose file with `docker-compose config` and checks the
deployment rules on the merged result: every LANDMARC service runs the one
image with init, a restart policy, a health check, UDP-only DDS and the site
file mounted read-only; the dashboard port is published; the discovery
variant makes every service a client of the discovery server.

Usage: check_compose.py SOURCE_DIR
"""
import os
import subprocess
import sys

import yaml

failures = []


def check(cond, message):
    if not cond:
        failures.append(message)


def config(src, files, profiles=()):
    cmd = ["docker-compose", "--project-directory", src]
    for f in files:
        cmd += ["-f", os.path.join(src, f)]
    for p in profiles:
        cmd += ["--profile", p]
    cmd += ["config"]
    env = dict(os.environ)
    env.pop("LANDMARC_SITE", None)
    env.pop("LANDMARC_DASHBOARD_PORT", None)
    r = subprocess.run(cmd, capture_output=True, text=True, env=env)
    if r.returncode != 0:
        failures.append(f"{' '.join(cmd)} failed: {r.stderr.strip()}")
        return {}
    return yaml.safe_load(r.stdout)


LANDMARC = {"gateway", "gateway-tcp", "aggregator", "locator-primary", "locator-standby",
            "monitor"}


def check_services(doc, name, want):
    services = doc.get("services", {})
    check(want <= set(services), f"{name}: services {sorted(want - set(services))} missing")
    for svc, spec in services.items():
        where = f"{name}: service {svc}"
        check(spec.get("init") is True, f"{where}: init is not true")
        check(spec.get("restart") in ("always", "unless-stopped", "on-failure"),
              f"{where}: no restart policy")
        check(spec.get("healthcheck", {}).get("test"), f"{where}: no health check")
        if svc not in LANDMARC:
            continue
        cmd = spec.get("command", [])
        check(isinstance(cmd, list) and cmd and cmd[0] in
              ("gateway", "aggregator", "locator", "monitor", "hub"),
              f"{where}: unknown command {cmd}")
        check("--transport=udp" in cmd, f"{where}: not UDP-only (--transport=udp)")
        check("--site=/etc/landmarc/site.json" in cmd, f"{where}: does not read the mounted site")
        check(any(a.startswith("--http-port=") for a in cmd), f"{where}: no --http-port for /healthz")
        test = " ".join(spec.get("healthcheck", {}).get("test", []))
        check("landmarc-healthcheck" in test, f"{where}: health check does not probe /healthz")
        vols = spec.get("volumes", [])
        site = [v for v in vols if (v.get("target") if isinstance(v, dict)
                                    else v.split(":")[1]) == "/etc/landmarc/site.json"]
        check(site, f"{where}: site file not mounted at /etc/landmarc/site.json")
        for v in site:
            src = v.get("source") if isinstance(v, dict) else v.split(":")[0]
            ro = v.get("read_only") if isinstance(v, dict) else v.endswith(":ro")
            check(os.path.isfile(src), f"{where}: mounted site {src} does not exist")
            check(ro, f"{where}: site file is not mounted read-only")
    return services


def main():
    src = os.path.abspath(sys.argv[1])
    base = config(src, ["docker-compose.yml"], ["readers"])
    services = check_services(base, "docker-compose.yml", LANDMARC)
    if services:
        ports = services["monitor"].get("ports", [])
        check(any(str(p.get("target") if isinstance(p, dict) else p).endswith("8080")
                  for p in ports), "monitor: dashboard port 8080 is not published")
        ids = [a for a in services["locator-primary"]["command"] if a.startswith("--strength=")]
        sids = [a for a in services["locator-standby"]["command"] if a.startswith("--strength=")]
        check(ids and sids and int(ids[0].split("=")[1]) > int(sids[0].split("=")[1]),
              "locators: the primary must have the higher --strength")
        # The TCP gateways start only with the readers profile.
        check(services["gateway-tcp"].get("profiles") == ["readers"],
              "gateway-tcp must belong to the readers profile only")
        check(not services["gateway"].get("profiles"), "gateway must start by default")

    disc = config(src, ["docker-compose.yml", "deploy/compose/docker-compose.discovery.yml"],
                  ["readers"])
    dservices = check_services(disc, "discovery variant", LANDMARC | {"discovery"})
    if dservices:
        check(dservices["discovery"]["command"][0] == "discovery",
              "discovery: does not run the discovery server")
        for svc in LANDMARC:
            env = dservices.get(svc, {}).get("environment", {})
            check(env.get("ROS_DISCOVERY_SERVER", "").endswith(":11811"),
                  f"discovery variant: {svc} is not a discovery-server client")

    secure = os.path.join(src, "deploy/compose/docker-compose.secure.yml")
    if os.path.exists(secure):
        sdoc = config(src, ["docker-compose.yml", "deploy/compose/docker-compose.secure.yml"],
                      ["readers"])
        check(not sdoc.get("services", {}).get("hub", {}).get("profiles"),
              "secure variant: the hub must start by default")
        for svc in LANDMARC | {"hub"}:
            spec = sdoc.get("services", {}).get(svc, {})
            env = spec.get("environment", {})
            profile = env.get("FASTRTPS_DEFAULT_PROFILES_FILE", "")
            check(profile == "/etc/landmarc/security/profile.xml",
                  f"secure variant: {svc} does not load the secured profiles file")
            identity = {"gateway-tcp": "gateway", "locator-primary": "locator",
                        "locator-standby": "locator"}.get(svc, svc)
            targets = {}
            for v in spec.get("volumes", []):
                if isinstance(v, dict):
                    targets[v.get("target")] = v.get("source")
                else:
                    parts = v.split(":")
                    targets[parts[1]] = parts[0]
            src_profile = targets.get(profile, "")
            check(src_profile.endswith(f"container-profiles/{identity}.xml"),
                  f"secure variant: {svc} mounts {src_profile or 'no profile'}, "
                  f"not {identity}'s")
            for f in ("identity_ca.cert.pem", "permissions_ca.cert.pem", "governance.smime",
                      "permissions.smime", f"{identity}.cert.pem", f"{identity}.key.pem"):
                check(f"/etc/landmarc/security/{f}" in targets,
                      f"secure variant: {svc} lacks /etc/landmarc/security/{f}")
            check(not any("/private" in (s or "") for s in targets.values()),
                  f"secure variant: {svc} mounts a CA private key")
            keys = [t for t in targets if t.endswith(".key.pem")]
            check(keys == [f"/etc/landmarc/security/{identity}.key.pem"],
                  f"secure variant: {svc} gets keys other than its own: {keys}")

    if failures:
        for f in failures:
            print("FAIL:", f)
        sys.exit(1)
    print("compose files valid:", "docker-compose.yml, deploy/compose/*.yml")


if __name__ == "__main__":
    main()
