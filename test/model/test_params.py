"""Parameter schema: the YAML carries exactly the defaults; bad values are named and refused."""

import dataclasses
import math
import textwrap

import pytest

from injector_sim.model.params import (
    PARAMETER_NAMES,
    InjectorParams,
    ParameterError,
    load_params_file,
    params_from_mapping,
    render_params_file,
)
from injector_sim.resources import default_params_path


def test_packaged_yaml_is_the_schema_defaults():
    assert load_params_file(default_params_path()) == InjectorParams()


def test_every_field_cites_a_source_and_numeric_fields_have_units_or_are_dimensionless():
    for f in dataclasses.fields(InjectorParams):
        assert f.metadata['source'], f.name
        assert f.metadata['description'], f.name


def _write(tmp_path, body):
    path = tmp_path / 'p.yaml'
    path.write_text(textwrap.dedent(body))
    return path


def test_missing_key_is_named(tmp_path):
    values = InjectorParams().to_dict()
    del values['stroke_m']
    with pytest.raises(ParameterError, match="missing parameter 'stroke_m'"):
        params_from_mapping(values)


def test_unknown_key_is_named(tmp_path):
    values = {**InjectorParams().to_dict(), 'strok_m': 1.0}
    with pytest.raises(ParameterError, match="unknown parameter 'strok_m'"):
        params_from_mapping(values)


@pytest.mark.parametrize('value', [math.nan, math.inf, -math.inf, -1.0, 0.0])
def test_non_finite_or_non_positive_mass_is_refused_with_value_and_range(value):
    with pytest.raises(ParameterError) as error:
        InjectorParams(plunger_mass_kg=value)
    text = str(error.value)
    assert 'plunger_mass_kg' in text and repr(value) in text and '> 0' in text


def test_wrong_type_is_refused():
    with pytest.raises(ParameterError, match='coil_resistance_ohm=.*has type str'):
        InjectorParams(coil_resistance_ohm='3')
    with pytest.raises(ParameterError, match='has type bool'):
        InjectorParams(stroke_m=True)


def test_driver_must_be_known():
    with pytest.raises(ParameterError, match="driver='pwm' is not allowed: expected one of"):
        InjectorParams(driver='pwm')


def test_inconsistent_friction_is_refused():
    with pytest.raises(ParameterError, match='must not exceed static_friction_coefficient'):
        InjectorParams(kinetic_friction_coefficient=0.7)


@pytest.mark.parametrize('inlet', [0.9e5, 5.6e5])
def test_pressure_difference_outside_the_working_range_is_refused(inlet):
    with pytest.raises(ParameterError, match='inlet_pressure_pa=.*Table 1'):
        InjectorParams(inlet_pressure_pa=inlet)


def test_non_positive_inductance_over_the_stroke_is_refused():
    with pytest.raises(ParameterError, match='L\\(x\\) = .* <= 0'):
        InjectorParams(inductance_at_seat_h=1e-6, inductance_gradient_h_per_m=-10.0)


def test_yaml_errors_name_the_file_and_key(tmp_path):
    path = _write(tmp_path, """\
        /**:
          ros__parameters:
            plunger_mass_kg: -5
        """)
    with pytest.raises(ParameterError, match='missing parameter'):
        load_params_file(path)
    body = '/**:\n  ros__parameters:\n' + ''.join(
        f'    {k}: {v!r}\n' if not isinstance(v, str) else f"    {k}: '{v}'\n"
        for k, v in {**InjectorParams().to_dict(), 'plunger_mass_kg': -5.0}.items())
    path.write_text(body)
    with pytest.raises(ParameterError, match=f'plunger_mass_kg=-5.0 .* in {path}'):
        load_params_file(path)


def test_yaml_integers_are_accepted_as_floats(tmp_path):
    values = {**InjectorParams().to_dict(), 'supply_voltage_v': 14}
    assert params_from_mapping(values).supply_voltage_v == 14.0


def test_broken_files_give_clear_errors(tmp_path):
    with pytest.raises(ParameterError, match='does not exist'):
        load_params_file(tmp_path / 'nope.yaml')
    with pytest.raises(ParameterError, match='not valid YAML'):
        load_params_file(_write(tmp_path, 'a: [1, 2\n'))
    with pytest.raises(ParameterError, match="no 'ros__parameters'"):
        load_params_file(_write(tmp_path, 'injector: {stroke_m: 1}\n'))
    two = ("'/**': {ros__parameters: {stroke_m: 0.0004}}\n"
           'injector: {ros__parameters: {stroke_m: 0.0003}}\n')
    with pytest.raises(ParameterError, match=r"2 node entries \('/\*\*', 'injector'\)"):
        load_params_file(_write(tmp_path, two))


def test_replace_validates_and_refuses_unknown_names():
    assert InjectorParams().replace(supply_voltage_v=14.0).supply_voltage_v == 14.0
    with pytest.raises(ParameterError, match='unknown parameter'):
        InjectorParams().replace(voltage=1.0)
    with pytest.raises(ParameterError, match='supply_voltage_v'):
        InjectorParams().replace(supply_voltage_v=-1.0)


def test_names_carry_units():
    dimensionless = {'static_friction_coefficient', 'kinetic_friction_coefficient',
                     'drag_coefficient', 'driver', 'pwm_hold_duty', 'discharge_coefficient',
                     'gas', 'lpg_propane_fraction', 'model', 'iron_characteristic',
                     'seat_restitution_coefficient', 'stop_restitution_coefficient',
                     'iron_initial_relative_permeability', 'iron_roschke_c_a',
                     'iron_roschke_c_b', 'iron_roschke_exponent', 'seat_discharge_coefficient',
                     'nozzle_discharge_coefficient', 'coil_turns'}
    suffixes = ('_kg', '_m', '_ohm', '_h', '_h_per_m', '_h_per_m2', '_h_per_m3', '_n_per_m',
                '_n_s_per_m', '_m2', '_kg_per_m3', '_m_per_s2', '_pa', '_v', '_hz', '_s', '_k',
                '_t', '_ohm_m', '_per_k', '_model')
    for name in PARAMETER_NAMES:
        assert name in dimensionless or name.endswith(suffixes), name


def test_packaged_yaml_is_generated_from_the_schema():
    assert default_params_path().read_text() == render_params_file(InjectorParams())


def test_extended_model_is_served_by_the_extended_stepper():
    """No silent paper-model fallback: the factory gives model=extended the extended
    automaton, unless every extension is switched to paper (then the paper's model is the
    same model, served compiled or by its Python stepper); the paper's classes refuse an
    extended configuration, and each constructor returns its own class."""
    from injector_sim.model.automaton.compiled_stepper import (
        CompiledStepper,
        serves_compiled,
    )
    from injector_sim.model.automaton.extended_stepper import ExtendedModel, ExtendedStepper
    from injector_sim.model.automaton.factory import model_for, stepper_for
    from injector_sim.model.automaton.stepper import InjectorModel, InjectorStepper
    from injector_sim.model.extensions import EXTENSION_SWITCHES

    extended = InjectorParams(model='extended')
    assert type(model_for(extended)) is ExtendedModel
    automaton = CompiledStepper if serves_compiled(model_for(extended), False) \
        else ExtendedStepper
    assert type(stepper_for(extended)) is automaton
    assert type(stepper_for(model_for(extended))) is automaton
    with pytest.raises(ValueError, match='extended model'):
        InjectorModel(extended)
    with pytest.raises(ValueError, match='extended model'):
        InjectorStepper(extended)
    with pytest.raises(TypeError, match='InjectorModel'):
        InjectorStepper(model_for(extended))
    all_paper = extended.replace(**dict.fromkeys(EXTENSION_SWITCHES.values(), 'paper'))
    paper_automaton = CompiledStepper if serves_compiled(model_for(all_paper), False) \
        else InjectorStepper
    assert type(stepper_for(all_paper)) is paper_automaton
    assert type(stepper_for(all_paper).model) is InjectorModel
    assert type(stepper_for(all_paper, record_transitions=True)) is InjectorStepper
    assert type(model_for(all_paper)) is InjectorModel
    assert type(InjectorStepper(all_paper)) is InjectorStepper
    assert type(stepper_for()) is paper_automaton


def test_no_import_circle_between_the_automata():
    """The paper's automaton does not import the extended one, nor the factory (which
    imports both)."""
    import ast
    from pathlib import Path

    import injector_sim.model.automaton.stepper as stepper

    tree = ast.parse(Path(stepper.__file__).read_text())
    imported = {node.module for node in ast.walk(tree) if isinstance(node, ast.ImportFrom)}
    imported |= {alias.name for node in ast.walk(tree) if isinstance(node, ast.Import)
                 for alias in node.names}
    assert not {m for m in imported if m and ('extended_stepper' in m or 'factory' in m)}


def test_every_extension_switch_offers_the_paper():
    from injector_sim.model.extensions import EXTENSION_SWITCHES

    for switch in EXTENSION_SWITCHES.values():
        assert dataclasses.fields(InjectorParams)[PARAMETER_NAMES.index(switch)].metadata[
            'choices'][0] == 'paper', switch


def test_yaml_floats_without_a_dot_are_written_as_floats():
    from injector_sim.model.params import _yaml_float

    assert _yaml_float(1e-06) == '1.0e-06' and _yaml_float(3.256e-05) == '3.256e-05'
    assert _yaml_float(1e+16) == '1.0e+16' and _yaml_float(0.75) == '0.75'
