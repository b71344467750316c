#!/usr/bin/env python3
"""The containers for real: builds the image with the shipped Dockerfile and
runs the shipped compose files on a real Docker engine.

  test_containers.py image    SRC [BUILD]      build the image; --help and ldd of every binary in it
                                               (with BUILD: the runtime stage plus that host
                                               build's binaries, not compiled again)
  test_containers.py compose  SRC CYCLONE_SUB  up, healthy, estimates, Cyclone DDS, failover, down
  test_containers.py variant  SRC discovery|secure   up, healthy, estimates flow, down
  test_containers.py scale    SRC              --scale locator-standby=2; TCP readers on 2 gateways
  test_containers.py faults   SRC              a missing site file, a bad domain id: exit with reason

Every compose project is named after this process (lmct<pid>) and brought
down with its volumes whatever happens, so runs never see each other's
containers. Needs root (or the docker group); exits 77 (skipped) when no
engine can be had. Timings go to stdout for the README's figures.
"""
import json
import os
import pathlib
import shutil
import socket
import subprocess
import sys
import tempfile
import threading
import time
import urllib.request

IMAGE = os.environ.get("LANDMARC_IMAGE", "landmarc:latest")
SKIP = 77


def log(msg):
    print(f"[{time.strftime('%H:%M:%S')}] {msg}", flush=True)


def run(cmd, check=True, timeout=None, env=None, capture=True, **kw):
    r = subprocess.run(cmd, capture_output=capture, text=True, timeout=timeout, env=env, **kw)
    if check and r.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} exited {r.returncode}:\n{r.stdout}\n{r.stderr}")
    return r


sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent.parent / "support"))
from free_port import free_port  # noqa: E402


def remove_orphaned_projects():
    """Removes the containers, networks and volumes of earlier test projects
    (lmct<pid>) whose process is gone, e.g. a run killed by a timeout."""
    label = "label=com.docker.compose.project"
    r = run(["docker", "ps", "-a", "--filter", label, "--format",
             '{{.ID}} {{.Label "com.docker.compose.project"}}'], check=False)
    stale = {}
    for line in r.stdout.split("\n"):
        cid, _, project = line.strip().partition(" ")
        pid = project[len("lmct"):] if project.startswith("lmct") else ""
        if pid.isdigit() and not os.path.exists(f"/proc/{pid}"):
            stale.setdefault(project, []).append(cid)
    for project, cids in sorted(stale.items()):
        log(f"removing {len(cids)} container(s) of {project}, left by a test run that is gone")
        run(["docker", "rm", "-f", "-v"] + cids, check=False)
        for kind in ("network", "volume"):
            ids = run(["docker", kind, "ls", "-q", "--filter", f"{label}={project}"],
                      check=False).stdout.split()
            if ids:
                run(["docker", kind, "rm"] + ids, check=False)


def prepare_engine(src):
    if os.geteuid() != 0:
        print("SKIP: needs root to start a Docker engine (CI runs as root)")
        sys.exit(SKIP)
    r = run([os.path.join(src, "deploy/docker/prepare-engine.sh")], check=False, timeout=1800)
    print(r.stdout, end="")
    if r.returncode != 0:
        raise RuntimeError(f"prepare-engine.sh failed:\n{r.stderr}")
    remove_orphaned_projects()


def http_get(url, timeout=5):
    with urllib.request.urlopen(url, timeout=timeout) as resp:
        return resp.status, resp.read().decode()


def wait_until(what, predicate, timeout_s, interval_s=1.0):
    """Polls predicate() (a value or None) until it gives a value."""
    deadline = time.monotonic() + timeout_s
    last_error = None
    while time.monotonic() < deadline:
        try:
            value = predicate()
            if value:
                return value
        except Exception as e:  # a refused connection while starting is normal
            last_error = e
        time.sleep(interval_s)
    raise RuntimeError(f"timed out after {timeout_s} s waiting for {what}"
                       + (f" (last error: {last_error})" if last_error else ""))


def site_tracking_ids(src, site_rel):
    with open(os.path.join(src, site_rel)) as f:
        site = json.load(f)
    return sorted(t["id"] for t in site.get("tracking_tags", site.get("trackingTags", [])))


class Project:
    """One compose project, always brought down with its volumes."""

    def __init__(self, src, files=("docker-compose.yml",), profiles=(), env=None, name=None):
        self.src = src
        self.name = name or f"lmct{os.getpid()}"
        self.base = ["docker-compose", "--project-directory", src, "-p", self.name]
        for f in files:
            self.base += ["-f", os.path.join(src, f)]
        for p in profiles:
            self.base += ["--profile", p]
        self.env = dict(os.environ)
        # Every port the project publishes on the host is a free one, so a
        # container of anything else on this engine that holds a default
        # port (8080, 8081, 1883) cannot stop the test.
        for var in ("LANDMARC_DASHBOARD_PORT", "LANDMARC_HUB_PORT", "LANDMARC_MQTT_PORT"):
            self.env[var] = str(free_port())
        self.env.update(env or {})

    def compose(self, *args, check=True, timeout=600):
        return run(self.base + list(args), check=check, timeout=timeout, env=self.env)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        if exc[0] is not None:
            r = self.compose("logs", "--no-color", "--tail", "60", check=False)
            print("---- docker-compose logs (last 60 lines each) ----\n" + r.stdout[-20000:])
        self.down()

    def leftovers(self):
        """The project's containers, networks and volumes that still exist."""
        label = f"label=com.docker.compose.project={self.name}"
        return (self.containers(),
                run(["docker", "network", "ls", "-q", "--filter", label]).stdout.split(),
                run(["docker", "volume", "ls", "-q", "--filter", label]).stdout.split())

    def down(self):
        t0 = time.monotonic()
        # docker-compose stops at the first object the engine refuses to remove
        # (a network whose last endpoint the engine has not yet released, seen
        # once in CI), leaving the volumes after it too: such a down is run
        # again, at most three times, and each retry is logged with the reason.
        for attempt in range(3):
            r = self.compose("down", "-v", "--remove-orphans", "-t", "10", check=False)
            if not any(self.leftovers()):
                break
            log(f"{self.name}: down left {self.leftovers()} (exit {r.returncode}: "
                f"{(r.stderr or '').strip()[-300:]}); again")
            time.sleep(1)
        log(f"{self.name}: down in {time.monotonic() - t0:.1f} s")

    def containers(self, service=None, all_states=True):
        cmd = ["docker", "ps", "-q", "--filter", f"label=com.docker.compose.project={self.name}"]
        if all_states:
            cmd.insert(2, "-a")
        if service:
            cmd += ["--filter", f"label=com.docker.compose.service={service}"]
        return [c for c in run(cmd).stdout.split() if c]

    def inspect(self, cid):
        return json.loads(run(["docker", "inspect", cid]).stdout)[0]

    def health(self):
        """{container name: health status} of the running project."""
        out = {}
        for cid in self.containers():
            d = self.inspect(cid)
            state = d["State"]
            out[d["Name"].lstrip("/")] = state.get("Health", {}).get("Status", state["Status"])
        return out

    def wait_healthy(self, expected, timeout_s):
        def all_healthy():
            h = self.health()
            return h if len(h) == expected and all(s == "healthy" for s in h.values()) else None
        try:
            return wait_until(f"{expected} healthy containers", all_healthy, timeout_s, 2)
        except RuntimeError:
            print(f"health now: {self.health()}")
            raise

    def assert_gone(self):
        leftovers, nets, vols = self.leftovers()
        if leftovers or nets or vols:
            raise RuntimeError(f"docker-compose down left containers {leftovers}, networks {nets}, "
                               f"volumes {vols}")
        log(f"{self.name}: no container, network or volume left")


def dashboard_estimates(port):
    status, body = http_get(f"http://127.0.0.1:{port}/api/estimates")
    if status != 200:
        return None
    data = json.loads(body)
    rows = data if isinstance(data, list) else data.get("estimates", data.get("tags", []))
    return {r.get("tag_id", r.get("tag")) for r in rows}


def wait_all_tags(port, tags, timeout_s):
    def have_all():
        seen = dashboard_estimates(port)
        return seen if seen is not None and set(tags) <= seen else None
    return wait_until(f"estimates of every tracking tag {tags} on /api/estimates", have_all,
                      timeout_s, 1)


# --- image ---------------------------------------------------------------------

BINARIES = ["landmarc", "landmarc-live", "landmarc-gateway", "landmarc-aggregator",
            "landmarc-locator", "landmarc-monitor", "landmarc-hub"]


def docker_build(args, what):
    r = run(["docker", "build"] + args, check=False, timeout=3600)
    if r.returncode != 0:
        print(r.stdout[-20000:], r.stderr[-5000:])
        raise RuntimeError(f"docker build of {what} failed")


def build_from_host_binaries(src, build_dir):
    """The Dockerfile's runtime stage, then the host build's binaries on top:
    the same image as `docker build .` but for -march (the host build's own),
    without compiling everything a second time."""
    runtime = IMAGE + "-runtime"
    docker_build(["--target", "runtime", "-t", runtime, src], "the runtime stage")
    context = tempfile.mkdtemp(prefix="landmarc-image-")
    try:
        os.makedirs(os.path.join(context, "bin"))
        for name in BINARIES:
            found = os.path.join(build_dir, "tools" if name == "landmarc" else "bin", name)
            if not os.access(found, os.X_OK):
                raise RuntimeError(f"{found}: not built (build the host tree first)")
            staged = os.path.join(context, "bin", name)
            shutil.copy2(found, staged)
            run(["strip", staged])
        with open(os.path.join(context, "Dockerfile"), "w") as f:
            f.write(f"FROM {runtime}\nCOPY bin/ /usr/local/bin/\n")
        docker_build(["-t", IMAGE, context], "the image from the host build")
    finally:
        shutil.rmtree(context, ignore_errors=True)


def cmd_image(src, build_dir=None):
    prepare_engine(src)
    t0 = time.monotonic()
    if build_dir:
        build_from_host_binaries(src, build_dir)
    else:
        docker_build(["-t", IMAGE, src], "the Dockerfile")
    build_s = time.monotonic() - t0
    size = int(run(["docker", "image", "inspect", "-f", "{{.Size}}", IMAGE]).stdout.strip())
    log(f"image {IMAGE}: built in {build_s:.0f} s, {size / 1e6:.0f} MB")

    # Every binary finds every shared library, and answers --help.
    script = "; ".join(
        [f"ldd /usr/local/bin/{b} | grep -q 'not found' && echo MISSING {b}" for b in BINARIES]
        + ["ldd /usr/bin/fast-discovery-server | grep -q 'not found' && echo MISSING discovery",
           "true"])
    r = run(["docker", "run", "--rm", "--entrypoint", "bash", IMAGE, "-c", script])
    if "MISSING" in r.stdout:
        raise RuntimeError(f"shared libraries missing in the image:\n{r.stdout}")
    for service in ["gateway", "aggregator", "locator", "monitor", "hub", "landmarc"]:
        r = run(["docker", "run", "--rm", IMAGE, service, "--help"], check=False)
        if r.returncode != 0 or "--help" not in r.stdout + r.stderr:
            raise RuntimeError(f"{service} --help in the image exited {r.returncode}:\n"
                               f"{r.stdout}{r.stderr}")
    r = run(["docker", "run", "--rm", IMAGE, "discovery", "--help"], check=False)
    if "Server" not in r.stdout + r.stderr and "server" not in r.stdout + r.stderr:
        raise RuntimeError(f"discovery --help: {r.stdout}{r.stderr}")
    # Lean: no compiler, no headers of -dev packages.
    r = run(["docker", "run", "--rm", "--entrypoint", "bash", IMAGE, "-c",
             "command -v g++ c++ cc gcc cmake; ls /usr/include/fastdds 2>/dev/null | head -1; "
             "dpkg -l | awk '$2 ~ /-dev(:|$)/ {print $2}'"], check=False)
    if r.stdout.strip():
        raise RuntimeError(f"the runtime image holds build tools or -dev packages:\n{r.stdout}")
    log("every binary runs --help and finds its libraries; no compiler or -dev package")


# --- compose --------------------------------------------------------------------

SITE = "deploy/sites/paper-standard.json"
# One 240 s window at the compose file's 60x simulated clock.
FAILOVER_WINDOW_WALL_S = 240 / 60


class CycloneListener:
    """The Cyclone DDS subscriber on the host, on the compose network's bridge:
    one CSV line per sample, locator_id in column 7."""

    def __init__(self, binary, domain, bridge_ip, workdir):
        cfg = os.path.join(workdir, "cyclonedds.xml")
        with open(cfg, "w") as f:
            f.write("<CycloneDDS><Domain id='any'><General><Interfaces>"
                    f"<NetworkInterface address='{bridge_ip}'/></Interfaces>"
                    "<AllowMulticast>true</AllowMulticast></General></Domain></CycloneDDS>")
        env = dict(os.environ, CYCLONEDDS_URI=f"file://{cfg}")
        self.proc = subprocess.Popen(["stdbuf", "-oL", binary, str(domain), "100000000", "3600"],
                                     stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True,
                                     env=env)
        self.samples = []  # (monotonic arrival, tag, locator_id)
        self.lock = threading.Lock()
        self.thread = threading.Thread(target=self._read, daemon=True)
        self.thread.start()

    def _read(self):
        for line in self.proc.stdout:
            cols = line.rstrip("\n").split(",")
            if len(cols) >= 7:
                with self.lock:
                    self.samples.append((time.monotonic(), cols[0], cols[6]))

    def since(self, t):
        with self.lock:
            return [s for s in self.samples if s[0] >= t]

    def stop(self):
        self.proc.terminate()
        try:
            self.proc.wait(10)
        except subprocess.TimeoutExpired:
            self.proc.kill()


def network_gateway(project):
    cid = project.containers("monitor")[0]
    nets = project.inspect(cid)["NetworkSettings"]["Networks"]
    net = next(iter(nets.values()))
    ip = run(["docker", "network", "inspect", "-f", "{{(index .IPAM.Config 0).Gateway}}",
              net["NetworkID"]]).stdout.strip()
    return ip


def main_pid(project, service):
    """Host pid of the service process inside a container (the child of its init)."""
    cid = project.containers(service, all_states=False)[0]
    top = run(["docker", "top", cid, "-eo", "pid,args"]).stdout.splitlines()[1:]
    for row in top:
        pid, args = row.strip().split(None, 1)
        if "/usr/local/bin/landmarc-" in args:
            return int(pid), cid
    raise RuntimeError(f"no landmarc process in {service}: {top}")


def cmd_compose(src, cyclone_subscriber):
    prepare_engine(src)
    domain = 225 + os.getpid() % 8  # away from the host tests' domains (20..219)
    port = free_port()
    tags = site_tracking_ids(src, SITE)
    work = tempfile.mkdtemp(prefix="landmarc-containers.")
    env = {"LANDMARC_DOMAIN_ID": str(domain), "LANDMARC_DASHBOARD_PORT": str(port)}
    env.pop("LANDMARC_SITE", None)
    with Project(src, env=env) as p:
        t0 = time.monotonic()
        p.compose("up", "-d")
        up_s = time.monotonic() - t0
        wait_all_tags(port, tags, 90)
        first_s = time.monotonic() - t0
        log(f"compose up -d returned in {up_s:.1f} s; every tracking tag on /api/estimates "
            f"{first_s:.1f} s after it")
        if first_s > 30 + up_s:
            raise RuntimeError(f"estimates for every tag took {first_s:.0f} s (promised: 30 s)")
        p.wait_healthy(6, 120)
        log(f"all 6 containers healthy by their own checks {time.monotonic() - t0:.1f} s after up")
        status, page = http_get(f"http://127.0.0.1:{port}/")
        if status != 200 or "<html" not in page.lower():
            raise RuntimeError(f"dashboard page: HTTP {status}")

        cyclone = CycloneListener(cyclone_subscriber, domain, network_gateway(p), work)
        try:
            def primary_owns_all():
                recent = cyclone.since(time.monotonic() - 6)
                owners = {tag: loc for _, tag, loc in recent}
                return owners if set(tags) <= set(owners) and \
                    all(v == "locator-primary" for v in owners.values()) else None
            owners = wait_until("Cyclone DDS samples of every tag from locator-primary",
                                primary_owns_all, 60)
            log(f"Cyclone DDS subscriber on the host receives landmarc/locations "
                f"({len(owners)} tags, written by locator-primary)")

            bound = 0.5 + FAILOVER_WINDOW_WALL_S + 1.0

            def every_tag_after(t, accept):
                """Arrival of the first sample after t of each tag, from a writer accept() likes."""
                first = {}
                for at, tag, loc in cyclone.since(t):
                    if accept(loc) and tag not in first:
                        first[tag] = at
                return first if set(tags) <= set(first) else None

            def primary_owns_all_since(t):
                recent = [x for x in cyclone.since(t) if x[0] > time.monotonic() - 6]
                owners = {tag: loc for _, tag, loc in recent}
                return owners if set(tags) <= set(owners) and \
                    all(v == "locator-primary" for v in owners.values()) else None

            # 1. The primary's container killed by the engine (a manual stop:
            # the restart policy leaves it down): the standby must take over
            # every tag within the bound (0.5 s lease + one window of wall
            # time, 240 s of site time at 60x, + 1 s for a loaded machine).
            cid = p.containers("locator-primary")[0]
            t_kill = time.monotonic()
            run(["docker", "kill", cid])
            log("docker kill of locator-primary's container")
            first = wait_until("estimates of every tag from the standby after the kill",
                               lambda: every_tag_after(t_kill, lambda loc: loc != "locator-primary"),
                               30, 0.1)
            gap = max(first.values()) - t_kill
            log(f"failover: every tag from the standby within {gap:.2f} s of the kill")
            if gap > bound:
                raise RuntimeError(f"failover took {gap:.2f} s, over the bound of {bound:.1f} s")
            run(["docker", "start", cid])
            t_back = time.monotonic()
            wait_until("the started primary to own every tag again",
                       lambda: primary_owns_all_since(t_back), 60)
            log(f"the started primary owns every tag again {time.monotonic() - t_back:.1f} s "
                "after docker start")

            # 2. SIGKILL of the service process inside the container: its init
            # exits, the restart policy brings the container back at once.
            # Whoever is first (standby or restarted primary), no tag may go
            # without an estimate for longer than the bound, and the restarted
            # primary must own every tag again.
            pid, cid = main_pid(p, "locator-primary")
            restarts = p.inspect(cid)["RestartCount"]
            t_kill = time.monotonic()
            os.kill(pid, 9)
            log(f"SIGKILL to the locator process in locator-primary (host pid {pid})")
            first = wait_until("estimates of every tag after the kill",
                               lambda: every_tag_after(t_kill, lambda loc: True), 30, 0.1)
            gap = max(first.values()) - t_kill
            log(f"every tag estimated again within {gap:.2f} s of the kill")
            if gap > bound:
                raise RuntimeError(f"estimates stopped for {gap:.2f} s, over {bound:.1f} s")

            def restarted():
                d = p.inspect(cid)
                return d["State"]["Running"] and d["RestartCount"] > restarts
            wait_until("the restart policy to restart locator-primary", restarted, 60)
            t_back = time.monotonic()
            wait_until("the restarted primary to own every tag again",
                       lambda: primary_owns_all_since(t_back), 60)
            log(f"the restarted primary owns every tag again "
                f"{time.monotonic() - t_back:.1f} s after its restart")
        finally:
            cyclone.stop()
        wait_all_tags(port, tags, 30)
        p.down()
        p.assert_gone()
    shutil.rmtree(work, ignore_errors=True)


def cmd_variant(src, variant):
    prepare_engine(src)
    domain = 225 + os.getpid() % 8
    port = free_port()
    tags = site_tracking_ids(src, SITE)
    files = ["docker-compose.yml", f"deploy/compose/docker-compose.{variant}.yml"]
    env = {"LANDMARC_DOMAIN_ID": str(domain), "LANDMARC_DASHBOARD_PORT": str(port)}
    expected = 6  # five services, two locators, the hub
    pki = None
    if variant == "discovery":
        expected = 7
    if variant == "secure":
        pki = os.path.join(src, "deploy/security/out")
        if not os.path.exists(os.path.join(pki, "container-profiles")):
            run([os.path.join(src, "deploy/security/make-pki.sh"), "--owner", "10001"])
    with Project(src, files=files, env=env) as p:
        t0 = time.monotonic()
        p.compose("up", "-d")
        wait_all_tags(port, tags, 120)
        log(f"{variant}: every tracking tag on /api/estimates {time.monotonic() - t0:.1f} s "
            "after up")
        p.wait_healthy(expected, 120)
        log(f"{variant}: all {expected} containers healthy")
        p.down()
        p.assert_gone()


def send_lines(host, port, lines):
    with socket.create_connection((host, port), timeout=10) as s:
        s.sendall("".join(lines).encode())
        s.shutdown(socket.SHUT_WR)
        s.settimeout(10)
        try:
            while s.recv(4096):
                pass
        except socket.timeout:
            pass


def cmd_scale(src):
    prepare_engine(src)
    domain = 225 + os.getpid() % 8
    port = free_port()
    tags = site_tracking_ids(src, SITE)
    env = {"LANDMARC_DOMAIN_ID": str(domain), "LANDMARC_DASHBOARD_PORT": str(port)}
    with Project(src, env=env) as p:
        p.compose("up", "-d", "--scale", "locator-standby=2")
        wait_all_tags(port, tags, 90)
        p.wait_healthy(7, 120)
        log("--scale locator-standby=2: 7 containers healthy, every tag estimated")
        p.down()
        p.assert_gone()

    # Real readers over TCP, split over two gateway replicas, no simulator:
    # an RSSI site's simulated detections sent as a reader would, in real
    # time and stamped with the sender's clock, readers R1/R2 to one replica
    # and the others to the second.
    rssi_site = "deploy/sites/paper-standard-rssi.json"
    rssi_tags = site_tracking_ids(src, rssi_site)
    work = tempfile.mkdtemp(prefix="landmarc-containers.")
    duration = 40
    run(["docker", "run", "--rm", "-v", f"{work}:/out", "--user", "0", IMAGE, "landmarc",
         "simulate", "--site", f"/etc/landmarc/sites/{os.path.basename(rssi_site)}",
         "--duration", str(duration), "--seed", "3", "--readings", "/out/readings.csv",
         "--truth", "/out/truth.csv"])
    rows = []
    with open(os.path.join(work, "readings.csv")) as f:
        header = f.readline().strip().split(",")
        col = {name: i for i, name in enumerate(header)}
        for line in f:
            v = line.strip().split(",")
            if len(v) == len(header):
                rows.append((float(v[col["time_s"]]), v[col["reader_id"]], v[col["tag_id"]],
                             v[col["value"]]))
    rows.sort()
    env2 = dict(env, LANDMARC_SITE=os.path.join(src, rssi_site), LANDMARC_WINDOW="5")
    with Project(src, profiles=["readers"], env=env2) as p:
        p.compose("up", "-d", "--scale", "gateway-tcp=2", "--scale", "gateway=0")
        wait_until("both TCP gateways and the aggregator to run", lambda: len(
            [c for c, st in p.health().items() if st in ("healthy", "starting")]) >= 6, 60)
        ports = []
        for i in (1, 2):
            out = p.compose("port", "--index", str(i), "gateway-tcp", "7000").stdout.strip()
            ports.append(int(out.rsplit(":", 1)[1]))
        t0 = time.time() + 2
        groups = [[r for r in rows if r[1] in ("R1", "R2")],
                  [r for r in rows if r[1] not in ("R1", "R2")]]
        sent = [0, 0]

        def reader(i):
            with socket.create_connection(("127.0.0.1", ports[i]), timeout=10) as sock:
                for t, reader_id, tag, value in groups[i]:
                    delay = t0 + t - time.time()
                    if delay > 0:
                        time.sleep(delay)
                    sock.sendall(f"{reader_id},{tag},{value},{t0 + t:.3f}\n".encode())
                    sent[i] += 1
        threads = [threading.Thread(target=reader, args=(i,)) for i in (0, 1)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        log(f"sent {sum(sent)} detections in real time over TCP to gateway replicas on ports "
            f"{ports} ({sent[0]} and {sent[1]})")
        wait_all_tags(port, rssi_tags, 30)
        log("TCP detections through two gateway replicas reached the estimates of every tag")
        p.down()
        p.assert_gone()
    shutil.rmtree(work, ignore_errors=True)


def cmd_faults(src):
    prepare_engine(src)
    port = free_port()
    work = tempfile.mkdtemp(prefix="landmarc-containers.")
    missing = os.path.join(work, "no-such-site.json")  # the engine makes a directory of it
    env = {"LANDMARC_DOMAIN_ID": "225", "LANDMARC_DASHBOARD_PORT": str(port),
           "LANDMARC_SITE": missing}
    with Project(src, env=env) as p:
        p.compose("up", "-d", "--no-start", check=False)
        r = p.compose("up", "-d", check=False)
        # Docker refuses to mount a missing file or makes a directory of it;
        # either way the service must say so and not run.
        def stopped_with_reason():
            logs = p.compose("logs", "--no-color", "aggregator", check=False).stdout
            return logs if "/etc/landmarc/site.json" in logs and "error" in logs else None
        if r.returncode == 0:
            logs = wait_until("the aggregator to log why it cannot start", stopped_with_reason, 60)
            log(f"missing site file: {logs.strip().splitlines()[-1]}")
        else:
            log(f"missing site file refused by docker-compose: {r.stderr.strip().splitlines()[-1]}")
    shutil.rmtree(work, ignore_errors=True)
    env = {"LANDMARC_DOMAIN_ID": "999", "LANDMARC_DASHBOARD_PORT": str(port)}
    with Project(src, env=env) as p:
        p.compose("up", "-d", "aggregator")
        def exited_with_reason():
            cid = p.containers("aggregator")[0]
            d = p.inspect(cid)
            logs = run(["docker", "logs", cid], check=False)
            text = logs.stdout + logs.stderr
            return text if "domain" in text.lower() and (
                d["RestartCount"] > 0 or not d["State"]["Running"]) else None
        text = wait_until("the aggregator to exit on domain 999", exited_with_reason, 60)
        log(f"LANDMARC_DOMAIN_ID=999: {text.strip().splitlines()[-1]}")


def main(argv):
    if len(argv) < 3:
        print(__doc__)
        return 2
    mode, src = argv[1], os.path.abspath(argv[2])
    t0 = time.monotonic()
    try:
        if mode == "image":
            cmd_image(src, os.path.abspath(argv[3]) if len(argv) > 3 else None)
        elif mode == "compose":
            cmd_compose(src, argv[3])
        elif mode == "variant":
            cmd_variant(src, argv[3])
        elif mode == "scale":
            cmd_scale(src)
        elif mode == "faults":
            cmd_faults(src)
        else:
            print(__doc__)
            return 2
    except RuntimeError as e:
        print(f"FAIL: {e}")
        return 1
    log(f"{mode}: passed in {time.monotonic() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
