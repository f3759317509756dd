"""The BPE system as a :class:`~pipeline.systems.base.System` (registered as ``bpe``)."""

from __future__ import annotations

from pipeline.dynamics.simulate import Trajectory
from pipeline.energy.ledger import Ledger
from pipeline.energy.loop_energy import LoopEnergy
from pipeline.systems.base import FieldType, PostProcessed, PrimitiveDisplay, RunField, SystemParts
from pipeline.systems.bpe.config import BPEInitialConfig, BPESystemConfig
from pipeline.energy.disturbance import DisturbanceConfig, DisturbanceInputs
from pipeline.systems.bpe.study import bpe_disturbance_inputs, bpe_size_hint, build_bpe_parts, postprocess_bpe

F, I, T, B, FL, TL = (FieldType.FLOAT, FieldType.INT, FieldType.TEXT, FieldType.BOOL,
                      FieldType.FLOAT_LIST, FieldType.TEXT_LIST)


class BPESystem:
    """Beam, piezoelectric pairs and the charge-amplifier loop (thesis section 3.2)."""

    name = "bpe"
    config_schema = BPESystemConfig
    ic_schema = BPEInitialConfig
    # Its feedback is the circuit: no full-state controller unless one is asked for.
    default_design = "none"
    run_fields = (
        RunField("zeta", F, "modal damping ratio [-]"),
        RunField("n_modes", I, "cantilever modes in the Rayleigh-Ritz model"),
        RunField("n_ratio", F, "transformer turns ratio N [-]"),
        RunField("stiffness_form", T, "thesis (BEAM1.M) or rayleigh_ritz (section 3.2.1)"),
        RunField("opamp_model", T, "the op-amp model the run names first"),
        RunField("loop", T, "closed (charge amplifier) or open (electrodes shorted)"),
        RunField("settling_time_5pct_s", F, "5 % settling of the first modal displacement, exact between samples [s]"),
        RunField("settling_time_5pct_open_s", F, "the same for the open loop from the same state [s]"),
        RunField("settling_time_5pct_sampled_s", F, "the same on the samples, as BEAM2.M (the thesis' figure) [s]"),
        RunField("settling_time_5pct_open_sampled_s", F, "the open loop's, on the samples, as BEAM2.M [s]"),
        RunField("stability_limit_positive", F, "largest stable N > 0 [-]"),
        RunField("stability_limit_negative", F, "most negative stable N [-]"),
        RunField("natural_frequencies_Hz", FL, "open-loop natural frequencies [Hz]"),
        RunField("vcc_V", F, "rail voltage of the constant-source model [V]"),
        RunField("iq_A", F, "quiescent current [A]"),
        RunField("opamp_cs_peak_power_W", F, "peak op-amp dissipation, constant-source model [W]"),
        RunField("opamp_peak_power_ratio", F, "constant-source over variable-source peak [-]"),
        RunField("patch_peak_voltages_V", FL, "peak voltage of each patch pair [V]"),
        RunField("patch_voltage_limits_V", FL, "voltage limit of each patch pair [V]"),
        RunField("opamp_peak_power_W", F, "peak op-amp dissipation, variable-source model [W]"),
        RunField("actuator_peak_voltage_V", F, "peak actuator-pair voltage [V]"),
        RunField("opamp_dissipation_ratio", F, "constant-source over variable-source energy [-]"),
        RunField("rating_exceeded", B, "an op-amp rating or a pair's voltage limit was exceeded"),
        # The physical parameters the model was built from.
        RunField("beam_length_m", F, "beam length [m]"),
        RunField("beam_width_m", F, "beam width [m]"),
        RunField("beam_thickness_m", F, "beam thickness [m]"),
        RunField("beam_density_kg_per_m3", F, "beam density [kg/m^3]"),
        RunField("beam_modulus_Pa", F, "beam Young's modulus [Pa]"),
        RunField("beam_poisson", F, "beam Poisson ratio [-]"),
        RunField("n_patches", I, "number of patches"),
        RunField("patch_names", TL, "patch names, in the model's order"),
        RunField("patch_start_m", FL, "patch start from the clamp [m]"),
        RunField("patch_end_m", FL, "patch end from the clamp [m]"),
        RunField("patch_thickness_m", FL, "thickness of one patch [m]"),
        RunField("patch_width_m", FL, "patch width [m]"),
        RunField("patch_faces", TL, "pair, top or bottom"),
        RunField("piezo_density_kg_per_m3", F, "piezo density [kg/m^3]"),
        RunField("piezo_poisson", F, "piezo Poisson ratio [-]"),
        RunField("piezo_modulus_x_Pa", F, "piezo modulus, x and z [Pa]"),
        RunField("piezo_modulus_y_Pa", F, "piezo modulus, y [Pa]"),
        RunField("piezo_d31_m_per_V", F, "strain constant d31 [m/V]"),
        RunField("piezo_d32_m_per_V", F, "strain constant d32 [m/V]"),
        RunField("piezo_d33_m_per_V", F, "strain constant d33 [m/V]"),
        RunField("piezo_relative_permittivity", F, "relative permittivity [-]"),
        RunField("quadrature_points", I, "Gauss-Legendre points per segment"),
        RunField("opamp_gain_k", F, "op-amp open-loop gain [-]"),
        RunField("r_i_ohm", F, "op-amp input resistance [ohm]"),
        RunField("r_o_ohm", F, "op-amp output resistance [ohm]"),
        RunField("c_f_F", F, "feedback capacitance [F]"),
        RunField("r_f_ohm", F, "feedback resistance [ohm]"),
        RunField("sensor_patch", I, "sensor patch (1-based)"),
        RunField("actuator_patch", I, "actuator patch (1-based)"),
        RunField("open_patches", T, "open-circuit patches (1-based, comma-separated)"),
    )
    #: Appended ledger channels that are an external supply (the supply analysis covers
    #: them beside the source primitives): the constant-source op-amp model's rails.
    supply_channels = ("opamp_rails",)
    #: Legend labels and colours of its primitives in every figure (piezo patches
    #: beyond two, and other names, are drawn with generated colours).
    display = {
        "beam_kinetic": PrimitiveDisplay(label="beam, kinetic", color="#9467bd"),
        "beam_potential": PrimitiveDisplay(label="beam, strain", color="#2ca02c"),
        "beam_damping": PrimitiveDisplay(label="beam damping", color="#1f77b4"),
        "opamp_source": PrimitiveDisplay(label="op-amp internal source", color="#d62728"),
        "output_resistor": PrimitiveDisplay(label="output resistor R_o", color="#ff7f0e"),
        "input_resistor": PrimitiveDisplay(label="input resistor R_i", color="#bcbd22"),
        "feedback_resistor": PrimitiveDisplay(label="feedback resistor R_f", color="#17becf"),
        "feedback_capacitor": PrimitiveDisplay(label="feedback capacitor C_f", color="#8c564b"),
        "piezo1_capacitance": PrimitiveDisplay(label="piezo 1 capacitance", color="#e377c2"),
        "piezo2_capacitance": PrimitiveDisplay(label="piezo 2 capacitance", color="#f7b6d2"),
        "piezo1_port": PrimitiveDisplay(label="piezo 1 port", color="#7f7f7f"),
        "piezo2_port": PrimitiveDisplay(label="piezo 2 port", color="#c7c7c7"),
        "transformer": PrimitiveDisplay(label="transformer", color="#aec7e8"),
        "opamp": PrimitiveDisplay(label="op-amp (R_i + R_o - source)", color="#000000"),
        "opamp_output": PrimitiveDisplay(label="op-amp output", color="#98df8a"),
        "opamp_rails": PrimitiveDisplay(label="op-amp rails", color="#8c564b"),
        "opamp_constant_source": PrimitiveDisplay(label="op-amp, constant-source model", color="#000000"),
    }
    stage_tables = {
        "root_locus": (
            RunField("n_ratio", F, "turns ratio N [-]"),
            RunField("pole", I, "pole index, sorted by imaginary part"),
            RunField("real_per_s", F, "real part [1/s]"),
            RunField("imag_rad_per_s", F, "imaginary part [rad/s]"),
        ),
        "frequency_response": (
            RunField("frequency_Hz", F, "frequency [Hz]"),
            RunField("magnitude_V_per_V", F, "open-loop sensor-to-actuator voltage magnitude [V/V]"),
        ),
        "open_loop_poles": (
            RunField("pole", I, "pole index, sorted by magnitude then angle"),
            RunField("real_per_s", F, "real part of a pole of BEAM2O.M's A_o (electrodes shorted) [1/s]"),
            RunField("imag_rad_per_s", F, "imaginary part [rad/s]"),
        ),
        "mode_shapes": (
            RunField("mode", I, "mode number (1 = fundamental)"),
            RunField("x_m", F, "position from the clamp [m]"),
            RunField("shape", F, "cantilever mode shape psi_n(x), psi_n(l) = 2 (-1)^(n+1) [-]"),
        ),
    }

    def size_hint(self, *, system: BPESystemConfig) -> dict | None:
        """Sizes for the study's memory guard (:func:`~pipeline.systems.bpe.study.bpe_size_hint`)."""
        return bpe_size_hint(system)

    def build(self, *, system: BPESystemConfig, ic: BPEInitialConfig) -> SystemParts:
        parts = build_bpe_parts(system=system, ic=ic)
        return SystemParts(model=parts.model, x0=parts.x0, ic_name=parts.ic_name, context=parts)

    def disturbance_inputs(self, *, disturbance: DisturbanceConfig, parts: SystemParts) -> DisturbanceInputs:
        """Point forces on the beam: ``tip``, and ``point`` at ``disturbance.position_m``
        (:func:`~pipeline.systems.bpe.study.bpe_disturbance_inputs`)."""
        return bpe_disturbance_inputs(parts=parts.context, position_m=disturbance.position_m)

    def postprocess(self, *, parts: SystemParts, loop_energy: LoopEnergy, trajectory: Trajectory,
                    ledger: Ledger) -> PostProcessed:
        return postprocess_bpe(parts=parts.context, loop_energy=loop_energy, trajectory=trajectory, ledger=ledger)


SYSTEM = BPESystem()
