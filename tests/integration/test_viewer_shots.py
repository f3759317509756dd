"""``make viewer-shots`` (analysis/viewer_shots.py) without a browser: one line naming what
is missing and how to install it, exit status 2, nothing written. (With Chromium it
renders the recordings in rerun's web viewer; that takes minutes and is run by hand.)"""

from __future__ import annotations

import pytest

from tests.conftest import ROOT


@pytest.fixture
def viewer_shots():
    from analysis import viewer_shots

    return viewer_shots


@pytest.mark.parametrize("chromium, says", [(None, "no Chromium found (install it: apt-get install chromium"),
                                            ("/nonexistent/chrome", "CHROMIUM=/nonexistent/chrome is not an executable")])
def test_no_browser_is_one_line_and_exit_2(viewer_shots, tmp_path, monkeypatch, capsys, chromium, says):
    monkeypatch.setenv("PATH", str(tmp_path / "empty"))
    if chromium is None:
        monkeypatch.delenv("CHROMIUM", raising=False)
    else:
        monkeypatch.setenv("CHROMIUM", chromium)
    out = tmp_path / "shots"
    assert viewer_shots.main(["--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("viewer-shots: ") and says in err, err
    assert not out.exists()


def test_the_makefile_has_the_target():
    text = (ROOT / "Makefile").read_text()
    assert "viewer-shots:" in text and "python -m analysis.viewer_shots --out outputs/viewer-shots" in text
