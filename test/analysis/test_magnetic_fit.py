"""The reluctance network as geometry, and its explicit identification on the paper's L(x):
a stroke sweep keeps the coil, the preset is its own fit bit for bit, the CLI writes the fit
into a params file with its source."""

import dataclasses

import pytest

from injector_sim.__main__ import main
from injector_sim.analysis.magnetic_fit import (
    FITTED_FIELDS,
    fit_magnetic_network,
    inductance_match,
)
from injector_sim.model.automaton.factory import stepper_for
from injector_sim.model.elements import physics
from injector_sim.model.elements.magnetics import MagneticCircuit
from injector_sim.model.params import (
    InjectorParams,
    ParameterError,
    load_params_file,
    render_params_file,
)
from injector_sim.resources import example_path

P = InjectorParams()
EXTENDED = InjectorParams(model='extended')
STROKES_M = (0.3e-3, 0.4e-3, 0.5e-3)


def test_identification_meets_the_paper_where_it_is_valid():
    for iron in ('roschke', 'linear'):
        p = fit_magnetic_network(dataclasses.replace(P, iron_characteristic=iron))
        circuit = MagneticCircuit.from_params(p)
        assert circuit.small_signal_inductance_h(0.0) == pytest.approx(
            P.inductance_at_seat_h, rel=1e-12)
        assert circuit.small_signal_inductance_gradient_h_per_m(0.0) == pytest.approx(
            P.inductance_gradient_h_per_m, rel=1e-12)
        assert circuit.small_signal_inductance_h(P.stroke_m) == pytest.approx(
            physics.inductance_h(P.stroke_m, P), rel=1e-12)
    match = inductance_match(MagneticCircuit.from_params(P), P)
    assert match.valid_lift_m == pytest.approx(10355.6 / 42e6)
    assert match.max_inductance_error < 0.01
    assert match.gradient_error_at_seat < 1e-12 and match.inductance_error_at_stop < 1e-12
    # Eq. 9 falls towards the stop; the network's gradient keeps rising.
    assert match.gradient_at_stop_h_per_m > 2 * match.paper_gradient_at_stop_h_per_m


def test_the_presets_network_is_its_own_fit_bit_for_bit():
    assert fit_magnetic_network(EXTENDED) == EXTENDED
    extended_file = load_params_file(example_path('valtek_type30_extended.yaml'))
    assert fit_magnetic_network(extended_file) == extended_file


def test_an_iron_path_longer_than_the_identified_reluctance_is_refused():
    with pytest.raises(ParameterError, match='iron path alone'):
        fit_magnetic_network(dataclasses.replace(P, iron_path_length_m=0.2))


def test_a_stroke_sweep_keeps_the_coil_and_its_gaps():
    """One injector with three lifts: the same turns, leakage and gap at the stop; the seat
    moves away (the seated inductance falls) and the opening delay grows with the stroke."""
    preset = MagneticCircuit.from_params(EXTENDED)
    delays, seated_inductances = [], []
    for stroke_m in STROKES_M:
        circuit = MagneticCircuit.from_params(EXTENDED.replace(stroke_m=stroke_m))
        assert (circuit.turns, circuit.leakage_inductance_h, circuit.constant_gap_m) == \
            (preset.turns, preset.leakage_inductance_h, preset.constant_gap_m)
        assert circuit.small_signal_inductance_h(stroke_m) == \
            pytest.approx(preset.small_signal_inductance_h(preset.stroke_m), rel=1e-12)
        seated_inductances.append(circuit.small_signal_inductance_h(0.0))
        stepper = stepper_for(EXTENDED.replace(stroke_m=stroke_m))
        stepper.command_pulse(1e-3, 5e-3)
        stepper.advance_to(20e-3)
        [report] = stepper.finish()
        delays.append(report.opening_delay_s)
    assert seated_inductances[0] > seated_inductances[1] > seated_inductances[2]
    assert delays[0] < delays[1] < delays[2]
    # The fit over another stroke is another coil: that is what the explicit step changes.
    refitted = fit_magnetic_network(EXTENDED.replace(stroke_m=STROKES_M[-1]))
    assert refitted.coil_turns > 1.2 * EXTENDED.coil_turns


@pytest.mark.parametrize('change', [{'seat_area_m2': 8e-6}, {'spring_stiffness_n_per_m': 900.0},
                                    {'plunger_mass_kg': 6e-3}])
def test_seat_spring_and_mass_leave_the_magnetic_circuit_alone(change):
    assert MagneticCircuit.from_params(EXTENDED.replace(**change)) == \
        MagneticCircuit.from_params(EXTENDED)


def test_identify_magnetics_writes_the_fit_with_its_source(tmp_path, capsys):
    start = EXTENDED.replace(stroke_m=0.5e-3)
    params_path = tmp_path / 'start.yaml'
    params_path.write_text(render_params_file(start))
    assert main(['identify', '--magnetics', '--params', str(params_path),
                 '--out', str(tmp_path / 'out')]) == 0
    lines = (tmp_path / 'out' / 'params.yaml').read_text().splitlines()
    fitted = load_params_file(tmp_path / 'out' / 'params.yaml')
    assert fitted == fit_magnetic_network(start) != start
    for name in FITTED_FIELDS:
        index = next(k for k, line in enumerate(lines) if line.startswith(f'    {name}:'))
        comment = lines[index - 1]  # the field's description and source
        assert 'over the 0.5 mm stroke' in comment and 'identify --magnetics' in comment
    assert 'coil_turns' in capsys.readouterr().out
