"""Recordings a user can inspect (issue 15, items 1-3 and 5): live streaming to a rerun
gRPC server that is running, one recording per sweep (multirun or batch) with a subtree
per point that every runs row points at, recordings that explain themselves, and job
lines that never interleave."""

from __future__ import annotations

import os
import re
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from analysis.loaders import load_runs
from pipeline.io.recording import entity_name, magnitude_groups, point_label, quiet
from tests.conftest import ROOT, run_cli

RERUN = Path(sys.executable).parent / "rerun"


def _free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def _entities(path: Path) -> str:
    printed = subprocess.run([RERUN, "rrd", "print", str(path)], capture_output=True, text=True, timeout=120)
    assert printed.returncode == 0, printed.stderr
    return printed.stdout + printed.stderr


def _wait_listening(port: int, timeout_s: float = 20.0) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        try:
            with socket.create_connection(("127.0.0.1", port), timeout=0.2):
                return
        except OSError:
            time.sleep(0.1)
    raise AssertionError(f"rerun server on port {port} did not start")


def test_a_run_streams_live_to_a_grpc_server_and_still_writes_its_file(tmp_path):
    port = _free_port()
    saved = tmp_path / "live.rrd"
    # Ctrl-C's default action in the server, which writes its file when interrupted: a
    # command started in the background by a shell (make test &) inherits SIGINT ignored.
    server = subprocess.Popen([RERUN, "--serve-grpc", "--port", str(port), "--save", str(saved)],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                              preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        _wait_listening(port)
        proc = run_cli(["system=smd", f"store.root={tmp_path / 'store'}", f"hydra.run.dir={tmp_path / 'h'}",
                        f"recording.connect=rerun+http://127.0.0.1:{port}/proxy"], cwd=ROOT)
        assert proc.returncode == 0, proc.stderr
        time.sleep(1.0)
    finally:
        server.send_signal(signal.SIGINT)
        server.wait(timeout=30)
    live = _entities(saved)
    for entity in ("/power/source/force", "/energy/dissipator/damper", "/run"):
        assert f"- {entity} -" in live or f"{entity} " in live, entity
    runs = load_runs(tmp_path / "store")
    assert len(runs) == 1 and Path(runs["recording_path"].iloc[0]).is_file()


def test_nothing_listening_is_one_warning_and_the_run_completes(tmp_path):
    port = _free_port()
    proc = run_cli(["system=smd", f"store.root={tmp_path / 'store'}", f"hydra.run.dir={tmp_path / 'h'}",
                    f"recording.connect=rerun+http://127.0.0.1:{port}/proxy"], cwd=ROOT)
    assert proc.returncode == 0, proc.stderr
    warnings = [ln for ln in (proc.stdout + proc.stderr).splitlines() if "nothing is listening" in ln]
    assert len(warnings) == 1
    runs = load_runs(tmp_path / "store")
    assert len(runs) == 1 and Path(runs["recording_path"].iloc[0]).is_file()


def test_spawn_without_a_display_warns_and_completes(tmp_path):
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    proc = subprocess.run([sys.executable, "-m", "pipeline", "system=smd", f"store.root={tmp_path / 'store'}",
                           f"hydra.run.dir={tmp_path / 'h'}", "recording.spawn=true"], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=240)
    assert proc.returncode == 0, proc.stderr
    assert sum("no display" in ln for ln in (proc.stdout + proc.stderr).splitlines()) == 1
    assert len(load_runs(tmp_path / "store")) == 1


def test_a_multirun_has_one_recording_with_every_point_and_job_lines_whole(tmp_path):
    store = tmp_path / "store"
    proc = run_cli(["-m", "system=smd", "system.zeta=0.1,0.4,0.7,1.0", "sim.samples=201", f"store.root={store}",
                    "hydra/launcher=joblib", "hydra.launcher.n_jobs=2", f"hydra.sweep.dir={tmp_path / 'h'}"],
                   cwd=ROOT, timeout=600)
    assert proc.returncode == 0, proc.stderr
    job_lines = [ln for ln in proc.stdout.splitlines() if "job " in ln and "run " in ln]
    assert len(job_lines) == 4
    # Each names its swept value (pipeline.cli.progress.job_line).
    assert all(re.fullmatch(r"job \d+ system\.zeta=\S+: run \S+ status=\w+ W0=\S+ J sources=\S+ J dissipated=\S+ J "
                            r"settling=\S+( s)? residual=\S+", ln) for ln in job_lines), job_lines
    runs = load_runs(store)
    paths = set(runs["recording_path"])
    assert len(paths) == 1
    (path,) = paths
    assert Path(path).is_file() and f"recording: {path}" in proc.stdout
    text = _entities(Path(path))
    # In numeric order, the index first (pipeline.io.recording.SweepRecording).
    for index, zeta in enumerate(("0.1", "0.4", "0.7", "1")):
        assert f"/points/{index:04d}_system.zeta_{zeta}/power/source/force" in text, zeta
        assert f"/sweep/source_energy_J/{index:04d}_system.zeta_{zeta}" in text, zeta


def test_a_batch_records_every_point_in_its_recording(tmp_path):
    store = tmp_path / "store"
    proc = run_cli(["system=smd", "batch.parameter=system.zeta", "batch.values=[0.2,0.6]", "sim.samples=101",
                    f"store.root={store}", f"hydra.run.dir={tmp_path / 'h'}", "batch.progress=false"], cwd=ROOT)
    assert proc.returncode == 0, proc.stderr
    runs = load_runs(store)
    assert len(runs) == 2 and runs["recording_path"].nunique() == 1
    path = Path(runs["recording_path"].iloc[0])
    text = _entities(path)
    for label in ("0000_system.zeta_0.2", "0001_system.zeta_0.6"):
        assert f"/points/{label}/energy/source/force" in text


def test_recordings_off_says_so_in_the_summary(tmp_path):
    proc = run_cli(["-m", "system=smd", "system.zeta=0.1,0.5", "sim.samples=51", f"store.root={tmp_path / 's'}",
                    "recording=off", f"hydra.sweep.dir={tmp_path / 'h'}"], cwd=ROOT)
    assert proc.returncode == 0, proc.stderr
    assert "recording: off" in proc.stdout
    assert load_runs(tmp_path / "s")["recording_path"].isna().all()


def test_rounding_noise_is_zero_and_scales_are_grouped():
    values = np.array([4.62e-17, -1e-20, 0.3, -0.2])
    assert np.array_equal(quiet(values, scale=0.05), [0.0, 0.0, 0.3, -0.2])
    groups = magnitude_groups({"opamp": 0.9, "r_o": 0.02, "r_i": 3e-6, "transformer": 0.0, "piezo": 1e-7})
    assert groups == [["opamp", "r_o"], ["r_i", "piezo"], ["transformer"]]
    assert point_label({"system.zeta": 0.25, "ic.x0": [1.0, 0.0]}, index=3) == "system.zeta=0.25,ic.x0=[1.0, 0.0]"
    assert point_label({}, index=3) == "point3"
    assert entity_name("system.zeta=0.25,ic.x0=[1.0, 0.0]") == "system.zeta_0.25_ic.x0__1.0__0.0_"
