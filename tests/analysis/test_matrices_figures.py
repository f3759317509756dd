"""Per-run figures of a ``system=matrices`` run (issue 27, item 5): the shares and the
panels draw every primitive of the run (per mode, patches, forces), the whole-model
terms under the labels and colours the system declares, the rest under their names."""

from __future__ import annotations

import matplotlib.colors
import numpy as np

from analysis.figures import draw_run_panels, draw_run_shares
from analysis.loaders import load_runs, load_totals
from analysis.plots.style import color_for, label_for
from pipeline.api import run_study
from pipeline.systems.matrices import SYSTEM


def _store_a_run(tmp_path):
    rng = np.random.default_rng(4)
    a = rng.normal(size=(3, 3))
    mats = {"M": a @ a.T + 3 * np.eye(3), "K": 10 * np.eye(3) + np.diag([1.0, 2.0], 1) + np.diag([1.0, 2.0], -1),
            "B": rng.normal(size=(3, 1)), "Theta": np.array([[0.5], [0.0], [-0.2]]), "Cp": np.array([0.3])}
    np.savez(tmp_path / "model.npz", **mats, dof_names=np.array(["base", "mid", "top"]), input_names=np.array(["amd"]))
    root = tmp_path / "store"
    out = run_study(["system=matrices", f"system.file={tmp_path / 'model.npz'}", "system.zeta=0.03",
                     "system.patches={1:{connection:shunt,r:2.0}}", "sim.horizon=3", "sim.samples=301"], store=root)
    return root, out


def test_a_matrices_run_gets_its_shares_and_panels(tmp_path):
    root, out = _store_a_run(tmp_path)
    names = list(load_totals(root, run_ids=[out.run_id])["primitive"])
    assert {"kinetic_mode_1", "damping_mode_3", "force_amd", "patch_1_shunt_resistor", "kinetic_energy"} <= set(names)
    panels = draw_run_panels(root=root, run_id=out.run_id)
    titles = [ax.get_title(loc="left") for ax in panels.axes]
    for name in names:
        assert any(t.startswith(f"{name} (") for t in titles), name
    power_ax = next(ax for ax in panels.axes if ax.get_title(loc="left").startswith("kinetic_energy ("))
    assert matplotlib.colors.same_color(power_ax.get_lines()[0].get_color(), SYSTEM.display["kinetic_energy"].color)
    shares = draw_run_shares(root=root, run_id=out.run_id)
    labels = [t.get_text().split("\n")[0] for t in shares.axes[0].get_yticklabels()]
    balance = load_totals(root, run_ids=[out.run_id]).query("kind != 'aggregate'")["primitive"]
    assert set(balance) <= set(labels), labels
    assert label_for("strain_energy") == "strain energy (K)" and color_for("force_amd") != color_for("damping")
    assert load_runs(root)["system"][0] == "matrices"
