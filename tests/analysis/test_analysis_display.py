"""A system's primitives are drawn with the labels and colours its plug-in declares, and a
primitive no plug-in declares still gets a label (its name) and a colour of its own, so a
new system's figures need no edit of analysis/."""

from __future__ import annotations

import matplotlib.colors
import numpy as np
import pandas as pd

from analysis.plots import plot_power_energy
from analysis.plots.style import color_for, label_for, primitive_display
from pipeline.io.display import display_table, system_display
from pipeline.systems import registry
from pipeline.systems.base import PrimitiveDisplay
from pipeline.systems.smd import SYSTEM as SMD
from pipeline.systems.smd import build_smd


def test_every_declared_display_is_a_label_and_a_colour():
    for name, system in registry().items():
        for primitive, display in system_display(name).items():
            assert isinstance(display, PrimitiveDisplay), (name, primitive)
            assert display.label.strip() and matplotlib.colors.is_color_like(display.color), (name, primitive)
    assert system_display("no_such_system") == {}


def test_the_smd_plugin_names_every_primitive_of_its_model():
    model = build_smd(mass=1.0, stiffness=1.0, zeta=0.15, damping=None)
    for primitive in model.primitives:
        declared = SMD.display[primitive.name]
        assert primitive_display(primitive.name) == declared == display_table()[primitive.name]
        assert color_for(primitive.name) == declared.color and label_for(primitive.name) == declared.label


def test_an_undeclared_primitive_gets_its_name_and_a_colour_made_from_it():
    names = [f"widget_{k}" for k in range(12)]
    assert not set(names) & set(display_table())
    colours = [color_for(n) for n in names]
    assert all(matplotlib.colors.is_color_like(c) for c in colours)
    assert colours == [color_for(n) for n in names]  # the same in every figure
    assert len(set(colours)) == len(names)
    assert [label_for(n) for n in names] == names


def _ledger(primitives: dict[str, str]) -> pd.DataFrame:
    """A two-primitive ledger of one run: an exchange of energy between a store and a
    dissipator or source, over 50 samples."""
    t = np.linspace(0.0, 1.0, 50)
    rows = []
    for k, (name, kind) in enumerate(primitives.items()):
        energy = (1.0 - np.exp(-t)) * (k + 1)
        rows.append(pd.DataFrame({"run_id": "r", "time_s": t, "primitive": name, "kind": kind,
                                  "power_W": np.exp(-t) * (k + 1), "energy_J": energy,
                                  "energy_simpson_J": energy,
                                  "stored_J": np.exp(-t) if kind == "storage" else np.nan}))
    return pd.concat(rows, ignore_index=True)


def test_a_figure_draws_declared_and_undeclared_primitives_alike():
    ledger = _ledger({"mass": "storage", "force": "source", "gizmo_resistor": "dissipator"})
    fig = plot_power_energy(ledger=ledger, primitives=["force", "gizmo_resistor"], title="t")
    lines = {line.get_label(): line for line in fig.axes[0].get_lines()}
    force = lines[f"{SMD.display['force'].label} (source)"]
    assert matplotlib.colors.same_color(force.get_color(), SMD.display["force"].color)
    gizmo = lines["gizmo_resistor (dissipator)"]
    assert matplotlib.colors.same_color(gizmo.get_color(), color_for("gizmo_resistor"))
