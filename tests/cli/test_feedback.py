"""What the command line says while it works (issue 29, item 3): stage lines for a run
that takes a while (and none for a quick one), multirun job lines with their swept values
and headline figures, "streaming to URL", a batch's progress when stderr is not a
terminal, and the count of the figures drawn."""

from __future__ import annotations

import io
import logging
import re


from pipeline.cli import progress
from pipeline.cli.app import main

QUICK = ["system=smd", "sim.samples=51", "recording=off"]


def _run(args, tmp_path, capsys) -> tuple[str, str]:
    main([*args, f"store.root={tmp_path / 'store'}", f"hydra.run.dir={tmp_path / 'h'}",
          f"hydra.sweep.dir={tmp_path / 'm'}"])
    captured = capsys.readouterr()
    return captured.out, captured.err


def test_a_run_past_the_quiet_time_says_each_stage_with_its_time(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(progress, "QUIET_S", 0.0)  # every run is "long"
    out, _ = _run(QUICK, tmp_path, capsys)
    stages = re.findall(r"\[pipeline\.cli\.progress\]\[INFO\] - ([a-z ]+?) (\d+\.\d\d) s$", out, flags=re.M)
    assert [name for name, _ in stages if name != "done in"] == ["build", "simulate", "ledger", "stage tables", "peaks", "write"]
    assert re.search(r"\[pipeline\.cli\.progress\]\[INFO\] - done in \d+\.\d\d s$", out, flags=re.M)
    assert out.index("done in") < out.index("run ")  # then the summary, as before


def test_a_quick_run_stays_quiet(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(progress, "QUIET_S", 60.0)  # a run well within the quiet time (the machine may be busy)
    out, _ = _run(QUICK, tmp_path, capsys)
    assert "pipeline.cli.progress" not in out and "\nrun " in "\n" + out


def test_stage_lines_come_once_the_quiet_time_has_passed():
    records = []
    handler = logging.Handler()
    handler.emit = records.append
    progress.log.addHandler(handler)
    progress.log.setLevel(logging.INFO)
    try:
        from pipeline.study.stages import Stage

        run = progress.RunProgress(quiet_s=0.2)
        run.clock.start(Stage.BUILD)
        run.clock.start(Stage.SIMULATE)
        assert records == []  # nothing yet
        import time

        time.sleep(0.4)
        said = [r.getMessage() for r in records]
        assert said[0].startswith("build ") and said[1] == "simulate ..."
        run.finish()
        said = [r.getMessage() for r in records]
        assert said[2].startswith("simulate ") and said[-1].startswith("done in ")
    finally:
        progress.log.removeHandler(handler)


def test_multirun_job_lines_name_their_swept_values_and_figures(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv(progress.SWEPT_ENV, raising=False)
    out, _ = _run(["-m", *QUICK, "system.zeta=0.1,0.5", "sim.horizon=4"], tmp_path, capsys)
    lines = [ln for ln in out.splitlines() if ln.startswith("job ")]
    assert len(lines) == 2
    for num, zeta in enumerate(("0.1", "0.5")):
        assert re.fullmatch(rf"job {num} system\.zeta={zeta}: run \S+ status=ok W0=\S+ J sources=\S+ J "
                            r"dissipated=\S+ J settling=\S+( s)? residual=\S+", lines[num]), lines[num]
    assert "sim.horizon" not in out.split("job 0")[1].split(":")[0]  # not swept, not named


def test_a_declared_sweep_names_its_keys_too(monkeypatch):
    monkeypatch.setenv(progress.SWEPT_ENV, "controller")
    shown = progress.swept_overrides(["controller=dlqr", "ic.mode=2", "store.root=/s", "sweep_id=x"],
                                     declared=["ic.mode"])
    assert shown == ["controller=dlqr", "ic.mode=2"]
    assert progress.command_line_sweeps(["system.zeta=0.1,0.2", "sim.samples=51", "controller=dlqr,place"]) \
        == ["system.zeta", "controller"]


def test_a_live_recording_says_where_it_streams(tmp_path, caplog, monkeypatch):
    from types import SimpleNamespace

    from pipeline.io import recording

    class Stream:  # rerun's RecordingStream, without a server to talk to
        def __init__(self, *args, **kwargs):
            self.sinks = ()

        def set_sinks(self, *sinks):
            self.sinks = sinks

    fake = SimpleNamespace(RecordingStream=Stream, FileSink=lambda path: ("file", path),
                           GrpcSink=lambda url: ("grpc", url))
    monkeypatch.setattr(recording, "_import_rerun", lambda: fake)
    url = "rerun+http://127.0.0.1:9876/proxy"
    with caplog.at_level(logging.INFO, logger="pipeline.io.recording"):
        stream = recording._Stream(path=tmp_path / "r.rrd", application_id="energyflow", recording_id="abc",
                                   live=url)
        recording._Stream(path=tmp_path / "s.rrd", application_id="energyflow", recording_id="def", live=None)
    assert ("grpc", url) in stream.stream.sinks
    assert caplog.text.count("streaming to") == 1 and f"streaming to {url} (recording abc)" in caplog.text


def test_batch_progress_when_stderr_is_not_a_terminal(monkeypatch):
    stream = io.StringIO()
    monkeypatch.setattr(progress, "PLAIN_INTERVAL_S", 0.0)
    assert list(progress.batch_progress(iter(range(3)), total=3, desc="batch system.zeta", stream=stream)) == [0, 1, 2]
    lines = stream.getvalue().splitlines()
    assert lines[0].startswith("batch system.zeta: 1/3 points (33 %) in ")
    assert lines[-1].startswith("batch system.zeta: 3/3 points (100 %)")
    # A batch done within the first interval says nothing.
    monkeypatch.setattr(progress, "PLAIN_INTERVAL_S", 60.0)
    quiet = io.StringIO()
    list(progress.batch_progress(iter(range(3)), total=3, desc="b", stream=quiet))
    assert quiet.getvalue() == ""


def test_a_batch_through_the_cli_says_its_progress_on_a_pipe(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(progress, "PLAIN_INTERVAL_S", 0.0)
    _, err = _run([*QUICK, "batch.parameter=system.zeta", "batch.values=[0.1,0.2]"], tmp_path, capsys)
    assert "batch system.zeta: 1/2 points" in err and "batch system.zeta: 2/2 points (100 %)" in err


def test_figures_count_what_they_drew(tmp_path, capsys, monkeypatch):
    from analysis.figures.cli import main as figures

    monkeypatch.chdir(tmp_path)
    _run(["experiment=fig4_1", "sim.samples=51", "recording=off"], tmp_path, capsys)
    status = figures(["--store", str(tmp_path / "store"), "--out", str(tmp_path / "figs"),
                      "--only", "fig4_1", "fig4_2", "--no-run-figures"])
    out = capsys.readouterr().out
    assert status == 0
    assert "drew 1 of 2 figures; 1 skipped (their runs are missing): fig4_2" in out.splitlines()
