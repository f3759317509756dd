"""The store on object storage: a local S3 (moto's server on a free loopback port), a
multirun on two joblib workers and a batch writing into ``s3://bucket/store`` at once,
then the loaders and the catalog reading it back."""

from __future__ import annotations

import json
import subprocess
import sys
from dataclasses import dataclass

import pytest

from tests.conftest_store import (
    BATCH_LINE,
    JOB_LINE,
    SWEEP_LINE,
    cli_env,
    completeness_problems,
    start,
)

AWS_NAMES = ("AWS_ENDPOINT_URL", "AWS_ACCESS_KEY_ID", "AWS_SECRET_ACCESS_KEY", "AWS_REGION", "AWS_ALLOW_HTTP",
             "AWS_CONDITIONAL_PUT", "AWS_SESSION_TOKEN", "AWS_PROFILE", "AWS_DEFAULT_REGION")


@dataclass
class S3:
    endpoint: str
    bucket: str

    def options(self, secret: str = "env-secret-for-tests") -> dict[str, str]:
        """delta-rs storage options for the local server (moto takes any key pair)."""
        return {"AWS_ENDPOINT_URL": self.endpoint, "AWS_ACCESS_KEY_ID": "testing", "AWS_SECRET_ACCESS_KEY": secret,
                "AWS_REGION": "us-east-1", "AWS_ALLOW_HTTP": "true", "AWS_CONDITIONAL_PUT": "etag"}


#: The server runs in a process of its own: deltalake's file handler
#: (``deltalake.fs.DeltaStorageHandler.open_input_file``, which the store's scans use for
#: object storage) holds the GIL while it waits for the response, so a server thread in
#: the reading process could never answer (the first remote scan would hang).
SERVER = """
import logging, sys
from moto.server import ThreadedMotoServer
for name in ("werkzeug", "moto"):
    logging.getLogger(name).setLevel(logging.ERROR)
server = ThreadedMotoServer(ip_address="127.0.0.1", port=0, verbose=False)
server.start()
host, port = server.get_host_and_port()
print(f"{host}:{port}", flush=True)
sys.stdin.read()  # until the test closes stdin
server.stop()
"""


@pytest.fixture(scope="module")
def s3(tmp_path_factory):
    import boto3

    log = tmp_path_factory.mktemp("moto") / "server.err"
    with open(log, "w") as err:
        server = subprocess.Popen([sys.executable, "-c", SERVER], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                  stderr=err, text=True)
    try:
        address = server.stdout.readline().strip()
        assert address, f"the moto server did not start: {log.read_text()}"
        endpoint = f"http://{address}"
        client = boto3.client("s3", endpoint_url=endpoint, aws_access_key_id="testing",
                              aws_secret_access_key="testing", region_name="us-east-1")
        client.create_bucket(Bucket="energyflow-test")
        yield S3(endpoint=endpoint, bucket="energyflow-test")
    finally:
        server.stdin.close()
        try:
            server.wait(timeout=20)
        except subprocess.TimeoutExpired:
            server.kill()
            server.wait()


@pytest.mark.slow
def test_multirun_on_two_workers_and_a_batch_into_s3(s3, tmp_path):
    from analysis.loaders import load_ledger, load_runs, load_totals
    from pipeline.io.store import Store

    root = f"s3://{s3.bucket}/store"
    options = s3.options()
    env_with_aws = cli_env(options, drop=AWS_NAMES)
    # The batch gets its endpoint and credentials from the config alone (no AWS_* in its
    # environment), with a secret that must not end up in the store.
    secret = "batch-secret-0f1e2d3c4b5a"
    batch_options = [f"+store.storage_options.{k}={v}" for k, v in s3.options(secret).items()]
    logs = tmp_path / "logs"
    # Both at once: two joblib workers and the batch commit to the same tables.
    multirun = start("pipeline", ["-m", "system=smd", "sim.samples=101", "recording=off", "controller.r=0.1,1,10",
                                  "hydra/launcher=joblib", "hydra.launcher.n_jobs=2", f"store.root={root}",
                                  f"hydra.sweep.dir={tmp_path}/h-sweep"], cwd=tmp_path, logs=logs, env=env_with_aws)
    batch = start("pipeline", ["system=smd", "sim.samples=101", "recording=off", "batch.parameter=system.zeta",
                               "batch.values=[0.1,0.4,0.7,1.0]", f"store.root={root}", *batch_options,
                               f"hydra.run.dir={tmp_path}/h-batch"], cwd=tmp_path, logs=logs,
                  env=cli_env(drop=AWS_NAMES))
    for proc in (multirun, batch):
        assert proc.wait(timeout=400) == 0, proc.describe()

    jobs = {run_id for _, run_id, _ in JOB_LINE.findall(multirun.stdout)}
    ((sweep_id, count),) = SWEEP_LINE.findall(multirun.stdout)
    assert int(count) == len(jobs) == 3, multirun.describe()
    ((batch_id, points),) = BATCH_LINE.findall(batch.stdout)
    assert points == "4", batch.describe()

    runs = load_runs(root, storage_options=options)
    assert len(runs) == 7 and not runs["run_id"].duplicated().any(), runs[["run_id", "sweep_id"]]
    assert set(load_runs(root, sweep_id=sweep_id, storage_options=options)["run_id"]) == jobs
    points_rows = runs[runs["batch_id"] == batch_id]
    assert sorted(points_rows["system.zeta"]) == [0.1, 0.4, 0.7, 1.0]
    assert sorted(runs.loc[runs["sweep_id"] == sweep_id, "controller.r"]) == [0.1, 1.0, 10.0]
    ledger = load_ledger(root, storage_options=options)
    counts = ledger.groupby(ledger["run_id"].astype(str)).size().to_dict()
    assert counts == {run_id: 101 * 4 for run_id in runs["run_id"]}
    assert ledger.duplicated(["run_id", "sample", "primitive"]).sum() == 0
    assert len(load_totals(root, storage_options=options)) == 7 * 4
    assert completeness_problems(root, storage_options=options) == []

    # No credential given as a storage option is recorded anywhere in the runs table.
    rows = Store(root, storage_options=options).scan("runs").to_pylist()
    leaks = sorted({key for row in rows for key, value in row.items() if secret in str(value)})
    assert not leaks, f"the batch's AWS secret is recorded in runs columns {leaks}"

    # The catalog reads it: credentials from the environment, or as --storage-option; a
    # few times each, since the delta-rs exit-time abort (exit status 134 / SIGABRT after
    # the output is printed) is intermittent.
    flags = [arg for k, v in options.items() for arg in ("--storage-option", f"{k}={v}")]
    procs = []
    for _ in range(2):
        procs.append(start("pipeline.store", ["list", "--store", root, "--json"], cwd=tmp_path, logs=logs,
                           env=env_with_aws))
        procs.append(start("pipeline.store", ["list", "--store", root, "--json", *flags], cwd=tmp_path, logs=logs,
                           env=cli_env(drop=AWS_NAMES)))
    for proc in procs:
        proc.wait()
    for proc in procs:
        listed = json.loads(proc.stdout)
        assert {row["run_id"] for row in listed} == set(runs["run_id"]), proc.describe()
    aborted = [p for p in procs if p.wait() != 0]
    assert not aborted, "\n\n".join(p.describe()[-800:] for p in aborted)
