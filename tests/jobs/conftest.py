"""Fixtures for job tests: a private Ray head: its own ports and temp dir, stopped by its own process ids.

Never ``ray stop`` (it kills every Ray on the machine, and other work may be running). The head's
processes are found by the unique temp dir in their command line, plus the children of ``ray start``.
"""
from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import psutil
import pytest

PORT_FLAGS = ("--port", "--dashboard-port", "--ray-client-server-port", "--node-manager-port",
              "--object-manager-port", "--dashboard-agent-listen-port", "--dashboard-agent-grpc-port",
              "--runtime-env-agent-port", "--metrics-export-port")


def free_ports(n: int) -> list[int]:
    socks, ports = [], []
    for _ in range(n):
        s = socket.socket()
        s.bind(("127.0.0.1", 0))
        socks.append(s)
        ports.append(s.getsockname()[1])
    for s in socks:
        s.close()
    return ports


WORKER_PORTS = 200  # the width of a node's --min/--max-worker-port window


def worker_port_base(avoid: list[int]) -> int:
    """A free port whose worker window holds none of ``avoid`` (Ray refuses a window overlapping its own
    component ports; random free ports often land inside one)."""
    for _ in range(100):
        base = free_ports(1)[0]
        if base + WORKER_PORTS < 65535 and not any(base <= p <= base + WORKER_PORTS for p in avoid):
            return base
    raise RuntimeError("no free worker port window found")


@dataclass
class RayHead:
    address: str  # GCS address, for ray.init
    dashboard: str  # http address, for ray job submit
    temp_dir: Path
    env: dict
    ports: list[int] = field(default_factory=list)  # every port the head took, worker window base last

    def processes(self) -> list[psutil.Process]:
        mine = []
        marker = str(self.temp_dir)
        for p in psutil.process_iter(["cmdline"]):
            try:
                if any(marker in part for part in (p.info["cmdline"] or [])):
                    mine.append(p)
            except (psutil.NoSuchProcess, psutil.AccessDenied):
                continue
        return mine

    def stop(self) -> None:
        procs = self.processes()
        family = set()
        for p in procs:
            family.add(p)
            try:
                family.update(p.children(recursive=True))
            except psutil.NoSuchProcess:
                pass
        for p in family:
            try:
                p.send_signal(signal.SIGTERM)
            except psutil.NoSuchProcess:
                pass
        _, alive = psutil.wait_procs(list(family), timeout=10)
        for p in alive:
            try:
                p.kill()
            except psutil.NoSuchProcess:
                pass
        shutil.rmtree(self.temp_dir, ignore_errors=True)


def start_head(temp_root: Path, num_cpus: int = 2) -> RayHead:
    # Ray keeps its sockets under temp_dir, whose path must stay short (AF_UNIX limit ~107 bytes).
    temp_dir = Path(f"/tmp/hl-ray-{os.getpid()}-{int(time.time() * 1000) % 10**8}")
    temp_dir.mkdir(parents=True)
    ports = free_ports(len(PORT_FLAGS))
    ports += [worker_port_base(ports)]
    bin_dir = Path(sys.executable).parent
    env = dict(os.environ, RAY_USAGE_STATS_ENABLED="0", PATH=f"{bin_dir}{os.pathsep}{os.environ.get('PATH', '')}",
               HF_HUB_OFFLINE="1")
    env.pop("RAY_ADDRESS", None)
    cmd = [str(bin_dir / "ray"), "start", "--head", f"--num-cpus={num_cpus}", "--num-gpus=0",
           f"--temp-dir={temp_dir}", "--include-dashboard=true", "--dashboard-host=127.0.0.1",
           "--disable-usage-stats", f"--min-worker-port={ports[-1]}", f"--max-worker-port={ports[-1] + WORKER_PORTS}"]
    cmd += [f"{flag}={port}" for flag, port in zip(PORT_FLAGS, ports)]
    done = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=120)
    head = RayHead(f"127.0.0.1:{ports[0]}", f"http://127.0.0.1:{ports[1]}", temp_dir, env,
                   ports + list(range(ports[-1], ports[-1] + WORKER_PORTS + 1)))
    if done.returncode != 0:
        head.stop()
        raise RuntimeError(f"ray start failed ({done.returncode}):\n{done.stdout[-3000:]}\n{done.stderr[-3000:]}")
    deadline = time.time() + 60
    while time.time() < deadline:
        probe = subprocess.run([str(bin_dir / "ray"), "job", "list", "--address", head.dashboard], env=env,
                               capture_output=True, text=True, timeout=60)
        if probe.returncode == 0:
            return head
        time.sleep(1)
    head.stop()
    raise RuntimeError(f"the Ray job server at {head.dashboard} did not come up:\n{probe.stderr[-2000:]}")


def add_worker_node(head: RayHead, num_cpus: int) -> None:
    """Join a second node (its own raylet and ports) to ``head`` on this machine; ``head.stop()`` stops it too
    (its processes carry the head's temp dir, the marker ``processes`` looks for)."""
    bin_dir = Path(sys.executable).parent
    flags = ("--node-manager-port", "--object-manager-port", "--runtime-env-agent-port", "--dashboard-agent-listen-port",
             "--dashboard-agent-grpc-port", "--metrics-export-port")
    taken = set(head.ports)
    ports = [p for p in free_ports(4 * len(flags)) if p not in taken][: len(flags)]  # none in the head's window
    base = worker_port_base(ports + head.ports)
    cmd = [str(bin_dir / "ray"), "start", f"--address={head.address}", f"--num-cpus={num_cpus}", "--num-gpus=0",
           "--disable-usage-stats", f"--min-worker-port={base}", f"--max-worker-port={base + WORKER_PORTS}"]
    cmd += [f"{flag}={port}" for flag, port in zip(flags, ports)]
    done = subprocess.run(cmd, env=head.env, capture_output=True, text=True, timeout=120)
    if done.returncode != 0:
        raise RuntimeError(f"ray start (worker) failed ({done.returncode}):\n{done.stdout[-2000:]}\n{done.stderr[-2000:]}")


@pytest.fixture(scope="module")
def ray_head(tmp_path_factory):
    """A private 2-CPU Ray head with a job server, for ``ray job submit`` tests."""
    head = start_head(tmp_path_factory.mktemp("ray"))
    yield head
    head.stop()


@pytest.fixture(scope="session")
def ray_cluster():
    """The helpers to start a private head and join worker nodes to it (for tests that shape their own cluster)."""
    return start_head, add_worker_node
