"""Recordings for object storage are staged in a private folder per process."""

from __future__ import annotations

# --------------------------------------------------------------------- private staging of recordings
STAGING_PROBE = """
import os, stat, sys
from pipeline.io.store import Store
path = Store("s3://bucket/prefix", storage_options={"AWS_REGION": "us-east-1"}).recording_path("r1")
folder = path.parent
print(folder, oct(stat.S_IMODE(folder.stat().st_mode)), os.getpid())
"""


def test_recordings_for_object_storage_are_staged_in_a_private_folder_per_process(tmp_path):
    import os
    import stat
    import subprocess
    import sys
    import tempfile
    from pathlib import Path

    from pipeline.io.store import Store

    store = Store("s3://bucket/prefix", storage_options={"AWS_REGION": "us-east-1"})
    path = store.recording_path("run-a")
    folder = path.parent
    assert path.name == "run-a.rrd"
    assert folder.is_dir() and folder.name != "energyflow-recordings"
    assert folder.parent == Path(tempfile.gettempdir())
    assert stat.S_IMODE(folder.stat().st_mode) == 0o700
    assert folder.stat().st_uid == os.getuid()
    # One folder for the process' runs; a local store keeps its recordings below its root.
    assert store.recording_path("run-b").parent == folder
    assert Store(tmp_path / "store").recording_path("run-a") == tmp_path / "store" / "recordings" / "run-a.rrd"
    # Another process has its own, and removes it when it exits.
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[2])}
    out = subprocess.run([sys.executable, "-c", STAGING_PROBE], env=env, capture_output=True, text=True,
                         timeout=60, check=True).stdout.split()
    other = Path(out[0])
    assert out[1] == "0o700" and int(out[2]) != os.getpid()
    assert other != folder and other.parent == folder.parent
    assert not other.exists()
