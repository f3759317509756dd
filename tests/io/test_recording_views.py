"""The views a recording opens with, read back from the ``.rrd`` file (issue 29, item 5):
a sweep's points coloured along a sequential map by their swept value and listed in
numeric order, legends that never cover the curves, the first point in "One point"; a
single run's primitives in distinct colours and its states and inputs on one view per
unit."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from pipeline.io.recording import (LEGEND_MAX_ENTRIES, OVERLAYS, SEQUENTIAL_ANCHORS, SweepPoint, SweepRecording,
                                   point_label, sweep_order_key, unit_of, write_recording)
from pipeline.study.build import build_study
from pipeline.study.result import execute_study
from tests.conftest import smd_config


def _chunks(path: Path, *, kind: str) -> list[tuple[str, dict]]:
    """(entity path, {component: value}) of every row of the file's last store of
    ``kind`` (``"blueprint"`` or ``"recording"``)."""
    from rerun.chunk import RrdReader

    reader = RrdReader(path)
    stores = reader.blueprints() if kind == "blueprint" else reader.recordings()
    assert len(stores) == 1, f"{path} holds {len(stores)} stores of kind {kind}"
    out = []
    for chunk in reader.stream(store=stores[-1]):
        for row in chunk.to_record_batch().to_pylist():
            out.append((str(chunk.entity_path), {k.split(":")[-1]: v for k, v in row.items()
                                                 if v is not None and "RowId" not in k}))
    return out


def _views(path: Path) -> dict[str, dict]:
    """The blueprint's views by their entity: name, origin, contents and legend."""
    views: dict[str, dict] = {}
    for entity, values in _chunks(path, kind="blueprint"):
        if not entity.startswith("/view/"):
            continue
        parts = entity.split("/")
        view = views.setdefault("/".join(parts[:3]), {})
        if len(parts) == 3:
            view.update(kind=values.get("class_identifier", [None])[0], name=values.get("display_name", [None])[0],
                        origin=values.get("space_origin", [None])[0])
        elif parts[3] == "ViewContents":
            view["contents"] = values.get("query", [])
        elif parts[3] == "PlotLegend":
            view["legend_visible"] = values.get("visible", [None])[0]
    return views


def _series_colors(path: Path) -> dict[str, int]:
    """The colour (packed RGBA) and name each series was given, by entity."""
    out = {}
    for entity, values in _chunks(path, kind="recording"):
        if "colors" in values:
            out[entity] = values["colors"][0]
    return out


def _rgb(packed: int) -> tuple[int, int, int]:
    return (packed >> 24) & 255, (packed >> 16) & 255, (packed >> 8) & 255


def _point(zeta: float) -> SweepPoint:
    t = np.linspace(0.0, 1.0, 50)
    decay = np.exp(-zeta * 10 * t)
    return SweepPoint(label=point_label({"system.zeta": zeta}, index=0), values={"system.zeta": zeta},
                      summary={"status": "ok"}, time_s=t, power_W={"damper": decay, "force": 0 * t},
                      energy_J={"damper": 1 - decay, "force": 0 * t}, kinds={"damper": "dissipator",
                                                                             "force": "source"},
                      stored_J=decay, initial_energy_J=1.0)


def test_a_sweep_is_coloured_and_listed_by_its_swept_value_with_legends_hidden(tmp_path):
    zetas = [0.9, 0.15, 0.05, 0.5, *np.linspace(0.2, 0.45, 27)]  # 31 points, not in order
    rec = SweepRecording(path=tmp_path / "s.rrd", sweep_id="s", parameters=["system.zeta"])
    for zeta in sorted(zetas, key=lambda z: sweep_order_key({"system.zeta": z}, ["system.zeta"])):
        rec.add(_point(float(zeta)))
    path = rec.finish()

    colors = _series_colors(path)
    for entity, _ in OVERLAYS:
        series = sorted(e for e in colors if e.startswith(f"/sweep/{entity}/"))
        assert len(series) == 31
        # The text order of the entities (the viewer's) is the numeric order of zeta.
        listed = [float(e.rsplit("zeta_", 1)[1]) for e in series]
        assert listed == [float(f"{z:.6g}") for z in sorted(zetas)] and listed[0] == 0.05 and listed[-1] == 0.9
        # Colours run along the sequential map from its first anchor to its last, in order
        # of zeta: the red channel of plasma rises monotonically over the anchors.
        rgb = [_rgb(colors[e]) for e in series]
        assert rgb[0] == SEQUENTIAL_ANCHORS[0] and rgb[-1] == SEQUENTIAL_ANCHORS[-1]
        assert all(a[0] <= b[0] for a, b in zip(rgb, rgb[1:])) and len(set(rgb)) > 20
    views = _views(path)
    overlays = [v for v in views.values() if v.get("origin", "").startswith("/sweep/") and v["kind"] == "TimeSeries"]
    assert len(overlays) == len(OVERLAYS)
    assert all(v["legend_visible"] is False for v in overlays)
    assert all("coloured by the swept value" in v["name"] for v in overlays)
    about = [v["text"][0] for e, v in _chunks(path, kind="recording") if e == "/sweep/about"]
    assert "system.zeta from 0.05 (dark) to 0.9 (bright), linear scale" in about[-1]
    assert about[-1].index("| system.zeta=0.15 |") < about[-1].index("| system.zeta=0.9 |")
    (one,) = [v for v in views.values() if v.get("origin", "").startswith("/points")]
    first = min(e for e in colors if e.startswith("/sweep/stored_energy_J/")).rsplit("/", 1)[1]
    assert one["origin"] == f"/points/{first}" and one["contents"] == [f"+ /points/{first}/energy/**"]


def test_a_log_spaced_sweep_is_coloured_on_a_log_scale(tmp_path):
    rs = [1e-3, 1e-2, 1e-1, 1.0, 10.0]
    rec = SweepRecording(path=tmp_path / "r.rrd", sweep_id="r", parameters=["system.zeta"])
    for r in rs:
        rec.add(_point(r))
    colors = _series_colors(rec.finish())
    rgb = [_rgb(colors[e]) for e in sorted(e for e in colors if e.startswith("/sweep/stored_energy_J/"))]
    # Evenly spaced in log: the middle value takes the map's middle anchor.
    assert rgb[2] == SEQUENTIAL_ANCHORS[len(SEQUENTIAL_ANCHORS) // 2]


@pytest.fixture(scope="module")
def run_recording(tmp_path_factory) -> Path:
    result = execute_study(build_study(smd_config(sim__samples=101)))
    return write_recording(result=result, path=tmp_path_factory.mktemp("rec") / "r.rrd", run_id="r")


def test_a_runs_primitives_have_distinct_colours_shared_by_power_and_energy(run_recording):
    colors = _series_colors(run_recording)
    primitives = {e.rsplit("/", 1)[1]: c for e, c in colors.items() if e.startswith("/energy/") and "residual" not in e}
    assert set(primitives) == {"mass", "spring", "damper", "force"}
    assert len(set(primitives.values())) == 4
    for entity, color in colors.items():
        if entity.startswith("/power/"):
            assert color == primitives[entity.rsplit("/", 1)[1]], entity
    stored = {e.rsplit("/", 1)[1]: c for e, c in colors.items() if e.startswith("/stored/")}
    assert stored["mass"] == primitives["mass"] and stored["total"] not in primitives.values()
    # The states and inputs in colours of their own, none a primitive's.
    signals = [c for e, c in colors.items() if e.startswith("/states/")]
    assert len(signals) == 3 and len(set(signals) | set(primitives.values())) == 7


def test_a_runs_states_and_inputs_are_on_one_view_per_unit(run_recording):
    views = _views(run_recording)
    signal_views = {v["name"]: v["contents"] for v in views.values() if v.get("origin") == "/states"}
    assert signal_views == {"States [m]": ["+ /states/position_m"], "States [m/s]": ["+ /states/velocity_m_per_s"],
                            "Inputs [N]": ["+ /states/force_N"]}
    # Few series: every legend shown (and none has more than the legend's limit).
    series_views = [v for v in views.values() if v["kind"] == "TimeSeries"]
    assert series_views and all(v["legend_visible"] is True for v in series_views)
    assert all(len(v.get("contents", [])) <= LEGEND_MAX_ENTRIES for v in series_views)


def test_units_are_read_from_the_names_suffix():
    assert [unit_of(n) for n in ("position_3_m", "velocity_1_m_per_s", "force_N", "actuator_voltage_v1_V",
                                 "shunt_current_a_A", "torque_N_m", "theta_rad", "q")] == \
        ["m", "m/s", "N", "V", "A", "N·m", "rad", "1"]


def test_points_known_ahead_are_coloured_as_they_are_sent(tmp_path):
    """A multirun's recording is written from the store, every point known: each overlay
    series carries its colour in the one row that names it (a viewer reading the file,
    or watching it live, never shows hashed colours first)."""
    zetas = [0.05, 0.15, 0.5, 0.9]
    rec = SweepRecording(path=tmp_path / "m.rrd", sweep_id="m", parameters=["system.zeta"],
                         expected=[{"system.zeta": z} for z in zetas])
    for zeta in zetas:
        rec.add(_point(zeta))
    path = rec.finish()
    rows: dict[str, list[dict]] = {}
    for entity, values in _chunks(path, kind="recording"):
        if entity.startswith("/sweep/") and "names" in values:
            rows.setdefault(entity, []).append(values)
    assert len(rows) == len(OVERLAYS) * len(zetas)
    assert all(len(r) == 1 and "colors" in r[0] for r in rows.values())
    firsts = sorted(e for e in rows if e.startswith("/sweep/stored_energy_J/"))
    assert _rgb(rows[firsts[0]][0]["colors"][0]) == SEQUENTIAL_ANCHORS[0]
    assert _rgb(rows[firsts[-1]][0]["colors"][0]) == SEQUENTIAL_ANCHORS[-1]
