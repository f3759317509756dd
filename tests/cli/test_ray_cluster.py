"""A sweep too large for one machine on a Ray cluster of two nodes (``ray start --head``
and a second node joining it, both on loopback), its chunks writing into one store on
object storage (the moto server of tests/store/test_store_s3.py): a worker node killed
midway, the sweep resumed, every point written once and only the missing ones computed
again (pipeline.cli.chunks; docs/cluster.md)."""

from __future__ import annotations

import signal
import socket
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest

from tests.conftest_store import cli_env, start
from tests.store.test_store_s3 import AWS_NAMES, s3  # noqa: F401  (the local S3 server, a module fixture)

pytestmark = [pytest.mark.ray, pytest.mark.slow]

REPO = Path(__file__).resolve().parents[2]

#: The sweep: 10,000 SMD points in 20 chunks of 500 (a chunk is what a lost node costs).
POINTS, CHUNKS = 10_000, 20

#: The nodes' and the driver's environment beside the AWS settings: one BLAS thread, the
#: checkout importable by every worker (a real cluster installs the package on each
#: machine instead), no usage report.
RAY_ENV = {"PYTHONPATH": str(REPO), "RAY_USAGE_STATS_ENABLED": "0", "RAY_DEDUP_LOGS": "0"}


#: Each node on an address of its own on loopback, as machines have theirs. Not
#: 127.0.0.1: Ray 2.61 takes that (and ``localhost``) to mean "this machine" and
#: advertises the default-route interface's address instead
#: (``ray._private.services.resolve_ip_for_localhost``), for ``ray start
#: --node-ip-address`` and ``ray.init(_node_ip_address=...)`` alike; the rest of
#: 127.0.0.0/8 is loopback on Linux too and is kept as given.
HEAD_IP, WORKER_IPS = "127.0.0.2", ("127.0.0.3", "127.0.0.4")


def free_port(host: str) -> int:
    with socket.socket() as sock:
        sock.bind((host, 0))
        return sock.getsockname()[1]


@dataclass
class Node:
    """One ``ray start --block`` in a session of its own, and what it started."""

    name: str
    popen: subprocess.Popen
    log: Path
    known: set[int] = field(default_factory=set)

    def processes(self) -> list:
        """Its processes now (``ray start`` itself, the raylet, its workers and agents),
        found from its process id: nothing of another Ray on this machine."""
        import psutil

        try:
            root = psutil.Process(self.popen.pid)
            found = [root, *root.children(recursive=True)]
        except psutil.NoSuchProcess:
            found = []
        self.known |= {p.pid for p in found}
        return found

    def kill(self) -> None:
        """SIGKILL every process of the node at once (a machine that dies)."""
        import psutil

        for proc in self.processes():
            try:
                proc.kill()
            except psutil.NoSuchProcess:
                pass
        self.popen.wait(timeout=30)

    def stop(self) -> None:
        """SIGTERM (``ray start --block`` then stops its processes), then SIGKILL whatever
        of the node is left, by process id."""
        procs = self.processes()
        if self.popen.poll() is None:
            self.popen.send_signal(signal.SIGTERM)
            try:
                self.popen.wait(timeout=20)
            except subprocess.TimeoutExpired:
                self.popen.kill()
                self.popen.wait(timeout=30)
        for proc in procs:
            if proc.is_running():  # the same process (psutil checks its start time)
                proc.kill()


class Cluster:
    """A head node and worker nodes on loopback addresses (:data:`HEAD_IP`,
    :data:`WORKER_IPS`), each with one CPU, no dashboard, every port chosen free, their
    session files under one temporary folder."""

    def __init__(self, *, env: dict, logs: Path):
        # Short: Ray's socket paths live under it (at most 107 characters).
        self.temp = Path(tempfile.mkdtemp(prefix="efray-", dir="/tmp"))
        self.env = env
        self.logs = logs
        self.port = free_port(HEAD_IP)
        self.address = f"{HEAD_IP}:{self.port}"
        self.nodes: list[Node] = []

    def _start(self, name: str, ip: str, args: list[str]) -> Node:
        ray = Path(sys.executable).with_name("ray")
        ports = {flag: free_port(ip) for flag in ("--node-manager-port", "--object-manager-port",
                                                "--dashboard-agent-listen-port", "--dashboard-agent-grpc-port",
                                                "--runtime-env-agent-port", "--metrics-export-port")}
        command = [str(ray), "start", "--block", f"--node-ip-address={ip}", "--num-cpus=1",
                   "--object-store-memory=80000000", f"--temp-dir={self.temp}", "--disable-usage-stats",
                   *[f"{flag}={port}" for flag, port in ports.items()], *args]
        self.logs.mkdir(parents=True, exist_ok=True)
        log = self.logs / f"ray-{name}.log"
        with open(log, "w") as out:
            popen = subprocess.Popen(command, env=self.env, stdout=out, stderr=subprocess.STDOUT,
                                     stdin=subprocess.DEVNULL, start_new_session=True, cwd=self.temp)
        node = Node(name=name, popen=popen, log=log)
        self.nodes.append(node)
        return node

    def start_head(self) -> Node:
        return self._start("head", HEAD_IP, ["--head", f"--port={self.port}", "--include-dashboard=false",
                                             f"--ray-client-server-port={free_port(HEAD_IP)}"])

    def add_worker(self, name: str, ip: str) -> Node:
        return self._start(name, ip, [f"--address={self.address}"])

    def wait_for(self, count: int, timeout: float = 120) -> list[str]:
        """The addresses of the cluster's live nodes once there are ``count`` of them
        (a driver of its own asks the cluster)."""
        probe = ("import json, ray\n"
                 f"ray.init(address='{self.address}', _node_ip_address='{HEAD_IP}', log_to_driver=False)\n"
                 "print(json.dumps([n['NodeManagerAddress'] for n in ray.nodes() if n['Alive']]))\n")
        deadline = time.monotonic() + timeout
        while True:
            for node in self.nodes:
                assert node.popen.poll() is None or node.name.startswith("killed"), \
                    f"ray node {node.name} exited: {node.log.read_text()[-2000:]}"
            proc = subprocess.run([sys.executable, "-c", probe], env=self.env, capture_output=True, text=True,
                                  timeout=120, cwd=self.temp)
            if proc.returncode == 0:
                import json

                alive = json.loads(proc.stdout.strip().splitlines()[-1])
                if len(alive) == count:
                    return sorted(alive)
            assert time.monotonic() < deadline, f"the cluster has not {count} nodes: {proc.stdout}{proc.stderr}"
            time.sleep(1)

    def stop(self) -> None:
        for node in reversed(self.nodes):
            node.stop()
        import shutil

        shutil.rmtree(self.temp, ignore_errors=True)


@pytest.fixture
def ray_cluster(s3, tmp_path):  # noqa: F811  (s3: the fixture imported above)
    env = cli_env({**s3.options(), **RAY_ENV}, drop=(*AWS_NAMES, "RAY_ADDRESS"))
    cluster = Cluster(env=env, logs=tmp_path / "logs")
    try:
        cluster.start_head()
        cluster.add_worker("worker", WORKER_IPS[0])
        yield cluster
    finally:
        cluster.stop()


def sweep_args(cluster: Cluster, *, root: str, sweep_dir: Path) -> list[str]:
    # Undamped by control (controller=none): the test is of the chunks, not of a design,
    # and each point costs a third less.
    return ["-m", "system=smd", "controller=none", "sim.samples=51", "recording=off", "batch.parameter=system.zeta",
            f"batch.linspace=[0.01,1.5,{POINTS}]", "batch.progress=false", f"batch.chunks={CHUNKS}",
            f"batch.chunk=range({CHUNKS})", "sweep_id=cluster-sweep", f"store.root={root}",
            f"hydra.sweep.dir={sweep_dir}", "hydra/launcher=ray",
            # The cluster the nodes make (not a local instance); the driver runs on the
            # head's machine, whose address it gives.
            f"hydra.launcher.ray.init.address={cluster.address}",
            f"+hydra.launcher.ray.init._node_ip_address={HEAD_IP}",
            # The launcher sets an object store size, which only a new instance takes.
            "+hydra.launcher.ray.init.object_store_memory=null",
            # One chunk per CPU; a chunk lost with its node fails the sweep (Ray would
            # otherwise retry it on another node, which the resume does here instead).
            "+hydra.launcher.ray.remote.num_cpus=1", "+hydra.launcher.ray.remote.max_retries=0"]


def test_a_sweep_on_two_nodes_survives_a_killed_node_and_resumes_only_its_missing_points(ray_cluster, s3, tmp_path):
    from analysis.loaders import load_runs
    from pipeline.io.store import Store

    cluster = ray_cluster
    started = time.monotonic()
    # Every node on its loopback address, none on the machine's network.
    assert cluster.wait_for(2) == [HEAD_IP, WORKER_IPS[0]]
    root = f"s3://{s3.bucket}/cluster"
    options = s3.options()
    store = Store(root, storage_options=options)
    logs = tmp_path / "logs"

    def written() -> int:
        try:
            return sum(store.count_runs(sweep_id="cluster-sweep").values())
        except Exception:  # no runs table yet
            return 0

    first = start("pipeline", sweep_args(cluster, root=root, sweep_dir=tmp_path / "sweep-1"), cwd=tmp_path,
                  logs=logs, env=cluster.env)
    # Midway: once a few chunks are in, the worker node dies with the chunk it computes.
    while written() < 3 * POINTS // CHUNKS:
        assert first.popen.poll() is None, first.describe()
        assert time.monotonic() - started < 600, "the sweep wrote too few chunks in 10 minutes"
        time.sleep(1)
    worker = cluster.nodes[1]
    worker.kill()
    worker.name = "killed-worker"
    killed_at = time.monotonic() - started
    # A new machine in the lost one's place: the sweep's other chunks go on on two nodes.
    cluster.add_worker("replacement", WORKER_IPS[1])
    assert first.wait(timeout=900) != 0, "the sweep lost a node's chunk and did not say so"
    before = load_runs(root, sweep_id="cluster-sweep", storage_options=options)
    assert 0 < len(before) < POINTS and before["job_num"].is_unique and before["run_id"].is_unique
    # A chunk's points are committed together: every chunk is whole or absent.
    per_chunk = before.groupby(before["job_num"] * CHUNKS // POINTS).size()
    assert set(per_chunk) == {POINTS // CHUNKS}, per_chunk

    # The sweep resumed on the cluster.
    assert cluster.wait_for(2) == [HEAD_IP, WORKER_IPS[1]]
    second = start("pipeline", sweep_args(cluster, root=root, sweep_dir=tmp_path / "sweep-2"), cwd=tmp_path,
                   logs=logs, env=cluster.env)
    assert second.wait(timeout=900) == 0, second.describe()
    assert f"sweep cluster-sweep: {POINTS} runs in" in second.stdout, second.describe()

    runs = load_runs(root, sweep_id="cluster-sweep", storage_options=options)
    assert len(runs) == POINTS and runs["run_id"].is_unique
    assert sorted(runs["job_num"]) == list(range(POINTS))  # each point once, none lost
    assert np.array_equal(runs.sort_values("job_num")["system.zeta"].to_numpy(), np.linspace(0.01, 1.5, POINTS))
    # Only the missing points ran again: the resume wrote exactly those the first left.
    kept = runs["run_id"].isin(before["run_id"])
    assert kept.sum() == len(before)
    assert set(runs.loc[~kept, "job_num"]) == set(range(POINTS)) - set(before["job_num"])
    assert (runs.loc[~kept, "created_utc"].min() > before["created_utc"].max())
    elapsed = time.monotonic() - started
    print(f"\ncluster sweep: {POINTS} points, {len(before)} written by the interrupted sweep (its worker "
          f"node killed at {killed_at:.0f} s), "
          f"{POINTS - len(before)} resumed; {elapsed:.0f} s in all", file=sys.stderr)
