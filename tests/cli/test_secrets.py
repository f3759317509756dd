"""Secrets (storage options) kept out of every file and console line, and multirun jobs
that cannot write reported a line each (issue 25, items 4 and 6).

A secret is given on the command line, in the environment and in a store YAML on Hydra's
search path; then every file under the test's folder (Hydra's outputs, the store,
its recordings) but the YAML itself, and both streams, are searched for it, as bytes.
"""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from pipeline.cli.secrets import redact_node, redact_text, secret_named
from pipeline.study.result import REDACTED, recorded_overrides
from tests.conftest import ROOT, run_cli

CLI_SECRET = "cli-Secret-7f3a9c1e5b"
TOKEN_SECRET = "cli-Token-2b8d4f6a0c"
ENV_SECRET = "env-Secret-4e6c8a0b2d"
YAML_SECRET = "yaml-Secret-9d1f3b5c7e"
SECRETS = (CLI_SECRET, TOKEN_SECRET, ENV_SECRET, YAML_SECRET)


def leaks(folder: Path, *streams: str, skip: tuple[Path, ...] = ()) -> list[str]:
    """Where any of the secrets appears: files under ``folder`` (recursively, as bytes;
    ``skip``: the user's own input files) and the streams."""
    found = []
    for path in sorted(folder.rglob("*")):
        if path.is_file() and not any(path.is_relative_to(s) for s in skip):
            data = path.read_bytes()
            found += [f"{path.relative_to(folder)}: {s}" for s in SECRETS if s.encode() in data]
    for i, text in enumerate(streams):
        found += [f"stream {i}: {s}" for s in SECRETS if s in text]
    return found


def secret_store_yaml(folder: Path) -> Path:
    """A config folder whose ``store=with_secret`` holds a secret in storage_options (for
    ``hydra.searchpath``)."""
    (folder / "store").mkdir(parents=True)
    (folder / "store" / "with_secret.yaml").write_text(textwrap.dedent(f"""\
        defaults:
          - store_schema
          - _self_
        storage_options:
          AWS_SECRET_ACCESS_KEY: {YAML_SECRET}
          AWS_REGION: us-east-1
        """))
    return folder


def test_the_redaction_rule():
    # Every storage option's value is redacted by the structural rule, whatever its name.
    assert recorded_overrides(["+store.storage_options.AWS_REGION=eu-west-1", "store.storage_options={a:b}",
                               "store={root:x,storage_options:{K:v}}", "store.root=s3://b/p", "system.zeta=0.1"]) == [
        f"+store.storage_options.AWS_REGION={REDACTED}", f"store.storage_options={REDACTED}",
        f"store={REDACTED}", "store.root=s3://b/p", "system.zeta=0.1"]
    node = {"store": {"root": "r", "storage_options": {"AWS_REGION": "us-east-1", "X": 3}},
            "hydra": {"overrides": {"task": ["+store.storage_options.AWS_SESSION_TOKEN=abc", "a=1"]},
                      "job": {"override_dirname": "+store.storage_options.K=v,w,a=1"}}}
    assert redact_node(node) == {
        "store": {"root": "r", "storage_options": {"AWS_REGION": REDACTED, "X": REDACTED}},
        "hydra": {"overrides": {"task": [f"+store.storage_options.AWS_SESSION_TOKEN={REDACTED}", "a=1"]},
                  "job": {"override_dirname": f"+store.storage_options.K={REDACTED},a=1"}}}
    # Overrides in free text (a launcher's echo, an error message) lose their values only.
    assert redact_text("(with a=1 +store.storage_options.K=abc) b=2") == f"(with a=1 +store.storage_options.K={REDACTED}) b=2"
    assert redact_text("x +store.storage_options.K=a,b c=1") == f"x +store.storage_options.K={REDACTED} c=1"
    assert redact_text("['+store.storage_options.K=v', 'a=1']") == f"['+store.storage_options.K={REDACTED}', 'a=1']"
    # A secret's value is also searched for in free text, in whatever form it appears.
    assert redact_text(f"store={{storage_options:{{K:'{CLI_SECRET} x'}}}}", [CLI_SECRET]) == \
        f"store={{storage_options:{{K:'{REDACTED} x'}}}}"
    # A failed job's overrides, which Hydra prints in the multirun's process.
    from hydra.core.utils import JobReturn

    from pipeline.cli.secrets import RedactSecrets

    job = JobReturn(overrides=[f"+store.storage_options.AWS_SECRET_ACCESS_KEY={CLI_SECRET}", "system.zeta=0.1"])
    RedactSecrets().on_job_end(config=None, job_return=job)
    assert job.overrides == [f"+store.storage_options.AWS_SECRET_ACCESS_KEY={REDACTED}", "system.zeta=0.1"]
    assert [n for n in ("AWS_SECRET_ACCESS_KEY", "AWS_SESSION_TOKEN", "AZURE_STORAGE_ACCOUNT_KEY",
                        "AWS_ACCESS_KEY_ID", "AWS_REGION", "AWS_ENDPOINT_URL") if secret_named(n)] == \
        ["AWS_SECRET_ACCESS_KEY", "AWS_SESSION_TOKEN", "AZURE_STORAGE_ACCOUNT_KEY"]


def test_hydra_writes_a_jobs_files_redacted_from_the_start(tmp_path, monkeypatch):
    """The job's ``.hydra`` files are written redacted by Hydra's own writer, so a secret
    is on disk at no moment (not only after the job's start rewrites them); a callback
    unpickled in a launcher's worker wraps the writer there too."""
    import pickle

    import hydra.core.utils as hydra_utils
    from omegaconf import OmegaConf

    from pipeline.cli.secrets import RedactSecrets

    pickled = pickle.dumps(RedactSecrets())
    written = []
    monkeypatch.setattr(hydra_utils, "_save_config",
                        lambda cfg, filename, output_dir: written.append((filename, OmegaConf.to_yaml(cfg))))
    pickle.loads(pickled)  # as in a launcher's worker, then the job writes its files
    task = OmegaConf.create({"store": {"root": "s3://b/s", "storage_options": {"AWS_SECRET_ACCESS_KEY": CLI_SECRET}}})
    hydra_utils._save_config(task, "config.yaml", tmp_path)
    overrides = OmegaConf.create([f"+store.storage_options.AWS_SECRET_ACCESS_KEY={CLI_SECRET}", "system=smd"])
    hydra_utils._save_config(overrides, "overrides.yaml", tmp_path)
    hydra_utils._save_config(OmegaConf.create({"hydra": {"job": {"override_dirname": f"x={CLI_SECRET}"}}}),
                             "hydra.yaml", tmp_path)
    assert [name for name, _ in written] == ["config.yaml", "overrides.yaml", "hydra.yaml"]
    assert not [name for name, text in written if CLI_SECRET in text], written
    assert "s3://b/s" in written[0][1] and "system=smd" in written[1][1]


def test_a_jobs_start_reads_back_only_the_files_changed_since_the_wrapped_writer(tmp_path, monkeypatch):
    """A job file the wrapped writer wrote is redacted already: the job's start does not
    parse it again (a tenth of a second a job); one changed since is rewritten."""
    import hydra.core.utils as hydra_utils
    from omegaconf import OmegaConf

    from pipeline.cli.secrets import RedactSecrets, written_redacted

    monkeypatch.setattr(hydra_utils, "_save_config", hydra_utils._save_config)  # restored after the test
    callback = RedactSecrets()  # wraps Hydra's writer
    store = {"root": "s3://b/s", "storage_options": {"AWS_SECRET_ACCESS_KEY": CLI_SECRET}}
    folder = tmp_path / ".hydra"
    hydra_utils._save_config(OmegaConf.create({"store": store}), "config.yaml", folder)
    hydra_utils._save_config(OmegaConf.create(["system.zeta=0.5"]), "overrides.yaml", folder)
    kept, changed = folder / "overrides.yaml", folder / "config.yaml"
    assert written_redacted(kept) and written_redacted(changed)
    assert CLI_SECRET not in changed.read_text()
    changed.write_text(changed.read_text() + f"note: {CLI_SECRET} and more\n")
    assert not written_redacted(changed) and written_redacted(kept)
    import pipeline.cli.secrets as secrets

    read_back = []
    rewrite = secrets.redact_yaml_file
    monkeypatch.setattr(secrets, "redact_yaml_file", lambda path, values=(): (read_back.append(Path(path).name),
                                                                              rewrite(path, values)))
    config = OmegaConf.create({"store": store, "hydra": {"output_subdir": ".hydra", "mode": "RUN",
                                                         "runtime": {"output_dir": str(tmp_path)}}})
    callback.on_job_start(config)
    assert CLI_SECRET not in changed.read_text()
    assert read_back == ["config.yaml", "hydra.yaml"], read_back  # hydra.yaml: not written by it here
    assert kept.read_text() == "- system.zeta=0.5\n"


def test_a_run_writes_and_prints_no_secret(tmp_path):
    store = tmp_path / "store"
    proc = run_cli(["system=smd", "sim.samples=51", f"store.root={store}",
                    f"+store.storage_options.AWS_SECRET_ACCESS_KEY={CLI_SECRET}",
                    f"+store.storage_options.AWS_SESSION_TOKEN={TOKEN_SECRET}"],
                   cwd=tmp_path, env={"AWS_SECRET_ACCESS_KEY": ENV_SECRET})
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert list(store.rglob("*.rrd")), "the run's recording is searched too"
    saved = list((tmp_path / "outputs" / "hydra").rglob("overrides.yaml"))
    assert saved and f"AWS_SECRET_ACCESS_KEY={REDACTED}" in saved[0].read_text()
    assert not leaks(tmp_path, proc.stdout, proc.stderr)


def test_a_file_that_cannot_be_rewritten_is_removed_not_left_with_its_secret(tmp_path, monkeypatch):
    from pipeline.cli.secrets import redact_yaml_file

    saved, clean = tmp_path / "config.yaml", tmp_path / "hydra.yaml"
    saved.write_text(f"store:\n  storage_options:\n    AWS_SECRET_ACCESS_KEY: {CLI_SECRET}\n")
    clean.write_text("a: 1\n")
    redact_yaml_file(saved)
    assert saved.read_text() == f"store:\n  storage_options:\n    AWS_SECRET_ACCESS_KEY: {REDACTED}\n"
    saved.write_text(f"store:\n  storage_options:\n    AWS_SECRET_ACCESS_KEY: {CLI_SECRET}\n")

    def full_disk(*args, **kwargs):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(Path, "write_text", full_disk)
    redact_yaml_file(saved)
    redact_yaml_file(clean)
    assert not saved.exists() and clean.read_text() == "a: 1\n"
    assert list(tmp_path.iterdir()) == [clean]


@pytest.mark.slow
def test_a_multirun_writes_and_prints_no_secret(tmp_path):
    # On the command line and in the environment, through the project's own Hydra app.
    store = tmp_path / "store"
    proc = run_cli(["-m", "system=smd", "sim.samples=51", "system.zeta=0.1,0.2", "hydra/launcher=joblib",
                    "hydra.launcher.n_jobs=2", f"store.root={store}",
                    f"+store.storage_options.AWS_SECRET_ACCESS_KEY={CLI_SECRET}",
                    f"+store.storage_options.AWS_SESSION_TOKEN={TOKEN_SECRET}"],
                   cwd=tmp_path, env={"AWS_SECRET_ACCESS_KEY": ENV_SECRET})
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "2 runs in" in proc.stdout and list(store.rglob("*.rrd"))
    echo = [line for line in (proc.stdout + proc.stderr).splitlines() if " : " in line and "#" in line]
    assert len(echo) == 2 and all(f"AWS_SESSION_TOKEN={REDACTED}" in line for line in echo), echo
    assert len(list((tmp_path / "outputs" / "hydra" / "multirun").rglob("multirun.yaml"))) == 1
    assert not leaks(tmp_path, proc.stdout, proc.stderr)


@pytest.mark.slow
def test_a_secret_in_a_store_yaml_is_in_no_file(tmp_path):
    # In a store YAML on Hydra's search path: a single run through the project's Hydra
    # app, a multirun through Hydra's own entry (--config-dir sends it there).
    config_dir = secret_store_yaml(tmp_path / "my_conf")
    (tmp_path / "empty_conf").mkdir()
    store = tmp_path / "store"
    common = [f"hydra.searchpath=[file://{config_dir}]", "system=smd", "sim.samples=51", "recording=off",
              "store=with_secret", f"store.root={store}"]
    single = run_cli(common, cwd=tmp_path)
    assert single.returncode == 0, single.stderr[-2000:]
    multi = run_cli(["-m", "--config-dir", str(tmp_path / "empty_conf"), *common, "system.zeta=0.1,0.2",
                     "hydra/launcher=joblib", "hydra.launcher.n_jobs=2"], cwd=tmp_path)
    assert multi.returncode == 0, multi.stderr[-2000:]
    assert "2 runs in" in multi.stdout
    configs = list((tmp_path / "outputs" / "hydra").rglob("config.yaml"))
    assert len(configs) == 3 and all(f"AWS_SECRET_ACCESS_KEY: {REDACTED}" in p.read_text() for p in configs)
    assert not leaks(tmp_path, single.stdout, single.stderr, multi.stdout, multi.stderr, skip=(config_dir,))


# --------------------------------------------------------------------- a job that cannot write
_LIMITED = textwrap.dedent("""
    import resource, signal, sys
    # The write then fails with EFBIG instead of the process being killed by SIGXFSZ.
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    limit = int(sys.argv[1])
    resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))
    from pipeline.cli.app import main
    main(sys.argv[2:])
""")


@pytest.mark.slow
def test_a_multirun_job_that_cannot_write_is_one_line_and_counted(tmp_path):
    # 100 kB: a 51-sample SMD run's files fit (the largest is some 40 kB), a 20001-sample
    # run's ledger (some 1.8 MB) does not; the limit holds for every joblib worker.
    store = tmp_path / "store"
    env = {**os.environ, "OMP_NUM_THREADS": "1", "HYDRA_FULL_ERROR": "0", "PYTHONPATH": str(ROOT)}
    proc = subprocess.run([sys.executable, "-c", _LIMITED, "100000", "-m", "system=smd", "recording=off",
                           "sim.samples=51,20001", "hydra/launcher=joblib", "hydra.launcher.n_jobs=2",
                           f"store.root={store}", f"+store.storage_options.AWS_SECRET_ACCESS_KEY={CLI_SECRET}"],
                          cwd=tmp_path, env=env, capture_output=True, text=True, timeout=240)
    assert proc.returncode == 1, proc.stderr
    assert "Traceback" not in proc.stderr and "Error executing job" not in proc.stderr, proc.stderr
    errors = [line for line in proc.stderr.splitlines() if line.startswith("error:")]
    assert len(errors) == 1, proc.stderr
    assert errors[0].startswith("error: job 1 (sim.samples=20001): the run could not be written to "
                                f"{store}: ") and "File too large" in errors[0], errors[0]
    assert "1 runs in" in proc.stdout and "(1 ok); 1 job failed" in proc.stdout, proc.stdout
    assert not leaks(tmp_path, proc.stdout, proc.stderr)
