"""An ill-posed or mistyped netlist (``system=network``) is refused before any work with
one line on stderr, exit status 2 and nothing written (issue 27, item 6): a floating
node, a loop of sources, a source that fixes a storage's state, unknown kinds, missing,
non-finite or non-positive values, wrong nodes, a node joining both domains, a bad
initial state."""

from __future__ import annotations

import pytest

from pipeline.cli.app import main

SPRING_AB = "+system.elements.k2={kind:spring,nodes:[b,a],value:1}"

BAD_NETLISTS = [
    (["system=network", "+system.elements.k2={kind:spring,nodes:[a,b],value:1}"],
     "node 'b' is floating: only k2 connects to it"),
    (["system=network_rlc", "+system.elements.v2={kind:voltage,nodes:[p1,ground]}"],
     "the sources vs, v2 form a loop of sources"),
    (["system=network_rlc", "+system.elements.C2={kind:capacitor,nodes:[p1,ground],value:1e-6}"],
     "the sources vs and the capacitor-like storages (masses, inerters, capacitors) C2 form a loop"),
    (["system=network", SPRING_AB, "+system.elements.f2={kind:force,nodes:[b]}"],
     "the sources f2 and the inductor-like storages (springs, inductors) k2 form a cut-set"),
    (["system=network", "+system.elements.g={kind:force,nodes:[a,ground]}",
      "+system.elements.h={kind:force,nodes:[b,a]}", SPRING_AB.replace("k2", "k3").replace("[b,a]", "[b,ground]")],
     "form a cut-set"),
    (["system=network", "system.elements.k.kind=sprung"], "system.elements.k.kind 'sprung' is not an element kind"),
    (["system=network", "system.elements.k.value=null"], "system.elements.k: give value, the stiffness [N/m]"),
    (["system=network", "system.elements.c.value=0"], "system.elements.c.value must be positive"),
    (["system=network", "system.elements.m.value=-1"], "system.elements.m.value must be positive (the mass [kg])"),
    (["system=network", "system.elements.k.value=nan"], "system.elements.k.value must be a finite number"),
    (["system=network", "+system.elements.f.value=1"], "a force source is the controller's input and takes no value"),
    (["system=network_piezo_shunt", "system.elements.p.value=0"], "system.elements.p.value must be non-zero"),
    (["system=network_piezo_shunt", "system.elements.p.capacitance=null"],
     "system.elements.p: give capacitance, the blocked capacitance [F]"),
    (["system=network", "+system.elements.R={kind:resistor,nodes:[a,ground],value:1}"],
     "node 'a' joins mechanical (m) and electrical (R) terminals"),
    (["system=network", "system.elements.k.nodes=[a]"], "system.elements.k.nodes must name 2 nodes"),
    (["system=network", "system.elements.k.nodes=[a,a]"], "system.elements.k.nodes joins node 'a' to itself"),
    (["system=network", "system.elements.m.nodes=[a,b]"], "a mass moves against the inertial frame"),
    (["system=network", "+system.elements.k.valeu=1"], "system.elements.k: a spring takes no valeu"),
    (["system=network", "+system.elements.t={kind:transformer,primary:[a,ground],value:2}"],
     "system.elements.t: a transformer needs secondary: [p, n]"),
    (["system=network", "~system.elements.m", "~system.elements.k", "ic.initial=null", "ic.x0=[]"],
     "the netlist stores no energy"),
    (["system=network", "+ic.initial.q=1"], "ic.initial: no storage 'q' in the netlist (storages: k, m)"),
    (["system=network", "ic.x0=[0.1,0]"], "ic: give exactly one of ic.initial"),
    (["system=network", "ic.initial=null", "ic.x0=[0.1]"], "ic.x0 must hold 2 values [displacement_k_m, "),
]


@pytest.mark.parametrize(("args", "message"), BAD_NETLISTS, ids=[" ".join(a[1:]) for a, _ in BAD_NETLISTS])
def test_a_bad_netlist_is_one_line_exit_2_and_nothing_written(args, message, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    store = tmp_path / "store"
    with pytest.raises(SystemExit) as exit_info:
        main([*args, f"store.root={store}"])
    assert exit_info.value.code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert err.startswith("error: ") and message in err, err
    assert not store.exists() and sorted(p.name for p in tmp_path.iterdir()) == []
