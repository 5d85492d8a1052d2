"""Parameter schema of the injector model: SI units in the names, a cited source per value.

One schema serves the CLI, the node and the tests. ``config/valtek_type30.yaml`` carries the same
values in the ROS 2 params-file layout, so the node reads it with ``--params-file`` and the core
reads it with :func:`load_params_file`.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any

DRIVER_KINDS = ('collapse', 'freewheel', 'flyback', 'peak_hold')
"""Drive circuits, see :mod:`injector_sim.model.elements.drivers`."""

GAS_KINDS = ('propane', 'butane', 'lpg', 'methane')
"""Gases of the flow model, see :mod:`injector_sim.model.elements.flow`."""

MODEL_KINDS = ('paper', 'extended')
"""``paper``: Szpica & Kusznier (2020) as published; ``extended``: the ``*_model`` choices below
(docs/physics_extensions.md). Every ``*_model`` set to ``paper`` is the paper bit for bit."""

EXTENDED_MODEL_SERVED = True
"""The extended model is served (its own automaton, ``ExtendedStepper``); False would refuse
``model='extended'`` rather than silently serve the paper's model."""

MAGNETIC_NETWORK_SOURCE = (
    'identified: the reluctance network fitted to L(0) and Eq. 9 over the 0.4 mm stroke '
    '(python -m injector_sim identify --magnetics; docs/physics_extensions.md Sec. 3)')
"""Source of the reluctance network's coil and gaps in the presets: fitted once, then geometry
(a change of stroke, area, spring or mass keeps them)."""

MAX_WORKING_PRESSURE_DIFFERENCE_PA = 4.5e5
"""Table 1: maximum working pressure, taken as rail pressure above manifold pressure."""


class ParameterError(ValueError):
    """A parameter value is missing, unknown, of the wrong type or outside what is allowed."""


def _choice(default: str, choices: tuple[str, ...], source: str, description: str) -> Any:
    return field(default=default, metadata={
        'source': source, 'choices': choices, 'unit': '',
        'description': description + ': ' + ', '.join(choices)})


def _param(default: Any, source: str, *, minimum: float | None = 0.0, exclusive: bool = True,
           maximum: float | None = None, unit: str = '', description: str = '') -> Any:
    return field(default=default, metadata={
        'source': source, 'minimum': minimum, 'exclusive_minimum': exclusive, 'maximum': maximum,
        'unit': unit, 'description': description})


@dataclass(frozen=True)
class InjectorParams:
    """Valtek Rail Type 30, as modelled by Szpica & Kusznier (2020); defaults are the paper's case.

    Each field's metadata names its source, its unit and its allowed range.
    """

    plunger_mass_kg: float = _param(
        5e-3, 'Table 2', unit='kg', description='mass of the piston and needle')
    stroke_m: float = _param(
        0.4e-3, 'Table 1', unit='m', description='plunger displacement from seat to stop')
    coil_resistance_ohm: float = _param(
        3.0, 'Table 1, Table 2', unit='ohm', description='coil resistance')
    inductance_at_seat_h: float = _param(
        10.392e-3, 'identified, see docs/model.md', unit='H',
        description='coil inductance with the plunger seated, L(0)')
    inductance_gradient_h_per_m: float = _param(
        0.990, 'Eq. 9', minimum=None, unit='H/m', description='dL/dx at the seat (Eq. 9 constant)')
    inductance_gradient_slope_h_per_m2: float = _param(
        10355.6, 'Eq. 9', minimum=None, unit='H/m^2', description='linear coefficient of dL/dx')
    inductance_gradient_curvature_h_per_m3: float = _param(
        -21e6, 'Eq. 9', minimum=None, unit='H/m^3', description='quadratic coefficient of dL/dx')
    spring_stiffness_n_per_m: float = _param(
        832.83, 'Fig. 4', unit='N/m', description='pressure spring stiffness')
    spring_preload_m: float = _param(
        0.75e-3, 'Table 2', minimum=0.0, exclusive=False, unit='m',
        description='initial tension of the spring x0, as a compression length')
    static_friction_coefficient: float = _param(
        0.61, 'Table 2', minimum=0.0, exclusive=False, description='mu_s')
    kinetic_friction_coefficient: float = _param(
        0.47, 'Table 2', minimum=0.0, exclusive=False, description='mu_k')
    viscous_friction_n_s_per_m: float = _param(
        0.009, 'Table 2', minimum=0.0, exclusive=False, unit='N s/m', description='mu_v')
    drag_coefficient: float = _param(
        1.0, 'Table 2', minimum=0.0, exclusive=False, description='c_d of the plunger')
    frontal_area_m2: float = _param(
        32.56e-6, 'Table 2 (A = A1)', minimum=0.0, exclusive=False, unit='m^2',
        description='characteristic frontal area of the plunger for aerodynamic drag')
    air_density_kg_per_m3: float = _param(
        1.2, 'Table 2', minimum=0.0, exclusive=False, unit='kg/m^3', description='rho')
    gravity_m_per_s2: float = _param(
        9.81, 'Table 2 (F_N = m g)', unit='m/s^2',
        description='gravitational acceleration giving the normal force F_N = m g')
    seat_area_m2: float = _param(
        10.618e-6, 'identified, see docs/model.md', minimum=0.0, exclusive=False, unit='m^2',
        description='effective area on which the rail-to-manifold pressure difference presses '
                    'the seated plunger (Eq. 5, corrected)')
    inlet_pressure_pa: float = _param(
        2e5, 'Table 2 (p1 = 1e5 Pa + p2)', unit='Pa', description='absolute gas pressure p1')
    manifold_pressure_pa: float = _param(
        1e5, 'Table 2 (p2)', unit='Pa', description='absolute inlet manifold pressure p2')
    supply_voltage_v: float = _param(
        12.0, 'Sec. 4, Table 2 (U = 12 V)', unit='V', maximum=60.0,
        description='supply voltage applied while the driver switch is on')
    driver: str = field(default='collapse', metadata={
        'source': 'Sec. 4 and Fig. 6 (phase D)', 'choices': DRIVER_KINDS, 'unit': '',
        'description': 'drive circuit: ' + ', '.join(DRIVER_KINDS)})
    flyback_clamp_voltage_v: float = _param(
        40.0, 'assumed: typical low-side injector driver clamp', unit='V', maximum=1000.0,
        description='clamp voltage across the coil after switch-off (driver=flyback)')
    pwm_hold_duty: float = _param(
        0.5, 'Szpica (2016), cited in Sec. 1', maximum=1.0,
        description='duty of the PWM hold phase (driver=peak_hold)')
    pwm_frequency_hz: float = _param(
        1000.0, 'assumed', unit='Hz', maximum=1e5,
        description='PWM frequency of the hold phase (driver=peak_hold)')
    peak_duration_s: float = _param(
        3.5e-3, 'assumed: about the full opening time', unit='s',
        description='full-voltage phase before PWM hold starts (driver=peak_hold)')
    nozzle_diameter_m: float = _param(
        2.5e-3, 'Table 1 (1.5-3.5 mm); 2.5 mm assumed', unit='m', maximum=10e-3,
        description='outlet nozzle diameter (flow model, beyond the paper)')
    discharge_coefficient: float = _param(
        0.8, 'assumed: typical sharp-edged orifice', maximum=1.0,
        description='discharge coefficient of the seat and nozzle (flow model)')
    gas: str = field(default='lpg', metadata={
        'source': 'assumed: LPG vapour', 'choices': GAS_KINDS, 'unit': '',
        'description': 'injected gas: ' + ', '.join(GAS_KINDS)})
    lpg_propane_fraction: float = _param(
        0.6, 'assumed: a common 60/40 propane/butane blend (mole fraction)', minimum=0.0,
        exclusive=False, maximum=1.0, description='propane mole fraction of LPG (gas=lpg)')
    gas_temperature_k: float = _param(
        313.15, 'assumed: vapour leaving a heated reducer', unit='K', maximum=500.0,
        description='gas temperature upstream of the seat (flow model)')

    # The extended model (docs/physics_extensions.md): used only with model='extended'; each
    # *_model choice 'paper' switches its extension off.
    model: str = _choice(
        'paper', MODEL_KINDS, 'docs/physics_extensions.md',
        'equations: the paper as published, or extended by the *_model choices below')
    seat_force_model: str = _choice(
        'face_pressure', ('paper', 'face_pressure'), 'docs/physics_extensions.md, Sec. 1',
        '(model=extended) seat pressure force: Eq. 5 step at lift-off, or seat area times '
        '(p1 - p_m(x)) with p_m between seat and nozzle in series (continuous in lift)')
    contact_model: str = _choice(
        'restitution', ('paper', 'restitution'), 'docs/physics_extensions.md, Sec. 2',
        '(model=extended) seat and stop impacts: perfectly inelastic, or Newton restitution '
        '(bounces)')
    seat_restitution_coefficient: float = _param(
        0.3, 'assumed: elastomer foot (Sec. 2); no measured value for this injector',
        minimum=0.0, exclusive=False, maximum=1.0,
        description='(contact_model=restitution) rebound/impact speed ratio at the seat')
    stop_restitution_coefficient: float = _param(
        0.3, 'assumed: elastomer foot (Sec. 2); no measured value for this injector',
        minimum=0.0, exclusive=False, maximum=1.0,
        description='(contact_model=restitution) rebound/impact speed ratio at the stop')
    contact_capture_height_m: float = _param(
        1e-6, 'assumed: about the static compression and roughness of the elastomer foot',
        unit='m', maximum=1e-4,
        description='(contact_model=restitution) a rebound that would rise less than this '
                    'is taken as resting contact (ends the bounce sequence)')
    magnetic_model: str = _choice(
        'reluctance', ('paper', 'reluctance'), 'docs/physics_extensions.md, Sec. 3',
        '(model=extended) magnetic circuit: Eq. 6/7/9, or a reluctance network (leakage, '
        'working gap, iron, eddy currents) identified on Eq. 9 at small current')
    iron_characteristic: str = _choice(
        'roschke', ('linear', 'roschke'), 'Modelica FluxTubes, Material.SoftMagnetic',
        '(magnetic_model=reluctance) iron B-H curve: constant initial permeability, or '
        "Roschke's mu_r(B) approximation (saturation)")
    eddy_current_model: str = _choice(
        'lumped', ('none', 'lumped'), 'Modelica FluxTubes, Basic.EddyCurrent',
        '(magnetic_model=reluctance) eddy currents in the solid core: none, or a lumped '
        'element V_m = G dPhi/dt (first-order lag of the flux)')
    pole_area_m2: float = _param(
        32.56e-6, 'Table 2 (A = A1), taken as the pole face of the working gap', unit='m^2',
        description='(magnetic_model=reluctance) cross-section of the working air gap')
    coil_turns: float = _param(
        126.98356883851963, MAGNETIC_NETWORK_SOURCE, minimum=1.0, exclusive=False,
        maximum=1e5, description='(magnetic_model=reluctance) turns N of the coil')
    constant_gap_m: float = _param(
        0.00027036584759389243, MAGNETIC_NETWORK_SOURCE, minimum=0.0, exclusive=False,
        unit='m', maximum=0.1,
        description='(magnetic_model=reluctance) air length g_c in series with the working '
                    'gap on the pole area (the gap left at the stop, radial gaps): the gap is '
                    'g_c + stroke - lift')
    leakage_inductance_h: float = _param(
        0.00958381226343679, MAGNETIC_NETWORK_SOURCE, unit='H', maximum=10.0,
        description='(magnetic_model=reluctance) leakage inductance L_sigma, the part of the '
                    'coil inductance that does not depend on the lift')
    iron_path_length_m: float = _param(
        40e-3, 'assumed: mean flux path through pole piece, plunger and housing', unit='m',
        maximum=1.0, description='(magnetic_model=reluctance) length of the iron path')
    iron_area_m2: float = _param(
        32.56e-6, 'assumed: the plunger cross-section (Table 2 A1) along the whole iron path',
        unit='m^2', description='(magnetic_model=reluctance) cross-section of the iron path')
    iron_initial_relative_permeability: float = _param(
        274.0, 'Modelica FluxTubes Material.SoftMagnetic.Steel.X6Cr17 (1.4016), after '
               'Roschke (2000)', minimum=1.0, exclusive=False,
        description='(magnetic_model=reluctance) mu_i, the small-signal permeability the '
                    'identification uses')
    iron_max_permeability_flux_density_t: float = _param(
        1.1, 'Modelica FluxTubes X6Cr17, after Roschke (2000)', unit='T',
        description='(iron_characteristic=roschke) B at maximum permeability, B_myMax')
    iron_roschke_c_a: float = _param(
        970.0, 'Modelica FluxTubes X6Cr17, after Roschke (2000)', minimum=0.0, exclusive=False,
        description='(iron_characteristic=roschke) coefficient c_a of mu_r(B)')
    iron_roschke_c_b: float = _param(
        1.2, 'Modelica FluxTubes X6Cr17, after Roschke (2000)', minimum=0.0, exclusive=False,
        description='(iron_characteristic=roschke) coefficient c_b of mu_r(B)')
    iron_roschke_exponent: float = _param(
        8.3, 'Modelica FluxTubes X6Cr17, after Roschke (2000)', minimum=1.0,
        description='(iron_characteristic=roschke) exponent n of mu_r(B)')
    iron_resistivity_ohm_m: float = _param(
        0.60e-6, 'EN 10088-1: 1.4016 (X6Cr17), 0.60 ohm mm^2/m at 20 C', unit='ohm m',
        description='(eddy_current_model=lumped) electrical resistivity of the core')
    eddy_core_length_m: float = _param(
        20e-3, 'assumed: solid round core (plunger and pole piece) carrying the gap flux',
        unit='m', minimum=0.0, exclusive=False, maximum=1.0,
        description='(eddy_current_model=lumped) length of solid round core; eddy conductance '
                    'G = length / (8 pi resistivity)')
    coil_resistance_model: str = _choice(
        'copper', ('paper', 'copper'), 'docs/physics_extensions.md, Sec. 4',
        '(model=extended) coil resistance: constant, or copper at coil_temperature_k')
    coil_temperature_k: float = _param(
        293.15, "operating condition; at the reference temperature R is Table 1's", unit='K',
        maximum=500.0, description='(coil_resistance_model=copper) winding temperature')
    coil_reference_temperature_k: float = _param(
        293.15, "IEC 60028 reference 20 C; Table 1's 3 ohm taken at 20 C", unit='K',
        maximum=500.0,
        description='(coil_resistance_model=copper) temperature at which R = coil_resistance_ohm')
    coil_temperature_coefficient_per_k: float = _param(
        3.93e-3, 'IEC 60028: annealed copper at 20 C', unit='1/K', minimum=0.0, exclusive=False,
        maximum=0.01, description='(coil_resistance_model=copper) resistance temperature '
                                  'coefficient alpha at the reference temperature')
    switch_off_model: str = _choice(
        'drain_clamp', ('paper', 'drain_clamp'), 'docs/physics_extensions.md, Sec. 5',
        "(model=extended, driver=collapse) the transistor key's switch-off: current cut at "
        'once, or the drain clamped at drain_clamp_voltage_v until the current is zero')
    drain_clamp_voltage_v: float = _param(
        45.0, 'assumed: an active clamp above the 35 V suppressed load dump of 12 V systems '
              '(ISO 16750-2)', unit='V', maximum=1000.0,
        description='(switch_off_model=drain_clamp) drain-to-ground clamp voltage; the coil '
                    'sees supply minus clamp while its current decays')
    flow_area_model: str = _choice(
        'series', ('paper', 'series'), 'docs/physics_extensions.md, Sec. 6',
        '(model=extended) flow: the smaller of seat curtain and nozzle, or the two in series '
        '(intermediate pressure solved)')
    seat_discharge_coefficient: float = _param(
        0.8, 'assumed: as discharge_coefficient (docs/flow.md)', maximum=1.0,
        description='(flow_area_model=series or seat_force_model=face_pressure) C_d of the '
                    'seat curtain')
    nozzle_discharge_coefficient: float = _param(
        0.81, 'Lichtarowicz, Duggins & Markland (1965): 0.827 - 0.0085 L/d at high Re, '
              'L/d = 2 assumed', maximum=1.0,
        description='(flow_area_model=series or seat_force_model=face_pressure) C_d of the '
                    'outlet nozzle')

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            _check_field(f, getattr(self, f.name))
        _check_consistency(self)

    # Derived quantities used on every step: computed once per parameter set.
    @cached_property
    def normal_force_n(self) -> float:
        """F_N = m g (Table 2)."""
        return self.plunger_mass_kg * self.gravity_m_per_s2

    @cached_property
    def static_friction_n(self) -> float:
        return self.static_friction_coefficient * self.normal_force_n

    @cached_property
    def kinetic_friction_n(self) -> float:
        return self.kinetic_friction_coefficient * self.normal_force_n

    @cached_property
    def seat_pressure_force_n(self) -> float:
        """Eq. 5 as identified: seat area times the rail-to-manifold pressure difference."""
        return self.seat_area_m2 * (self.inlet_pressure_pa - self.manifold_pressure_pa)

    def replace(self, **changes: Any) -> InjectorParams:
        """A validated copy with ``changes`` applied."""
        unknown = sorted(set(changes) - set(PARAMETER_NAMES))
        if unknown:
            raise ParameterError(f'unknown parameter {unknown[0]!r}; known: '
                                 + ', '.join(PARAMETER_NAMES))
        return dataclasses.replace(self, **changes)

    def with_supply_voltage(self, volts: float) -> InjectorParams:
        """:meth:`replace` for the supply voltage alone, checking only that field: no other
        field's validity or derived quantity depends on the supply (``_check_consistency``,
        the cached properties), and the supply-voltage input changes it up to every
        millisecond, where a full validation (~40 us) would dominate."""
        check_supply_voltage_v(volts)
        changed = object.__new__(InjectorParams)
        changed.__dict__.update(self.__dict__)
        changed.__dict__['supply_voltage_v'] = volts
        return changed

    def to_dict(self) -> dict[str, Any]:
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}


PARAMETER_NAMES: tuple[str, ...] = tuple(f.name for f in dataclasses.fields(InjectorParams))
PARAMETER_FIELDS: dict[str, dataclasses.Field] = {
    f.name: f for f in dataclasses.fields(InjectorParams)}
_SUPPLY_FIELD = PARAMETER_FIELDS['supply_voltage_v']


def _allowed(meta: Mapping[str, Any]) -> str:
    if 'choices' in meta:
        return 'one of ' + ', '.join(meta['choices'])
    low, high = meta['minimum'], meta['maximum']
    parts = ['a finite number']
    if low is not None:
        parts.append(('> ' if meta['exclusive_minimum'] else '>= ') + f'{low:g}')
    if high is not None:
        parts.append(f'<= {high:g}')
    return ' '.join(parts[:1]) + ((' ' + ' and '.join(parts[1:])) if parts[1:] else '')


def check_supply_voltage_v(volts: float) -> None:
    """ParameterError unless ``volts`` is a valid ``supply_voltage_v`` (the supply input's
    check, :meth:`InjectorParams.with_supply_voltage`)."""
    _check_field(_SUPPLY_FIELD, volts)


def _check_field(f: dataclasses.Field, value: Any) -> None:
    meta = f.metadata
    if 'choices' in meta:
        if not isinstance(value, str) or value not in meta['choices']:
            raise ParameterError(f'{f.name}={value!r} is not allowed: expected {_allowed(meta)}')
        return
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ParameterError(f'{f.name}={value!r} has type {type(value).__name__}: expected '
                             f'{_allowed(meta)} [{meta["unit"] or "1"}]')
    low, high = meta['minimum'], meta['maximum']
    bad = not math.isfinite(value)
    bad = bad or (low is not None and (value <= low if meta['exclusive_minimum'] else value < low))
    bad = bad or (high is not None and value > high)
    if bad:
        raise ParameterError(f'{f.name}={value!r} is not allowed: expected {_allowed(meta)} '
                             f'[{meta["unit"] or "1"}]')


def _check_consistency(p: InjectorParams) -> None:
    if p.model == 'extended' and not EXTENDED_MODEL_SERVED:
        raise ParameterError(
            "model='extended' is not allowed yet: its elements exist (docs/physics_extensions.md)"
            ' but the stepper does not serve them; use the elements directly')
    if p.kinetic_friction_coefficient > p.static_friction_coefficient:
        raise ParameterError(
            f'kinetic_friction_coefficient={p.kinetic_friction_coefficient!r} is not allowed: '
            f'it must not exceed static_friction_coefficient={p.static_friction_coefficient!r}')
    difference = p.inlet_pressure_pa - p.manifold_pressure_pa
    if not 0.0 <= difference <= MAX_WORKING_PRESSURE_DIFFERENCE_PA:
        raise ParameterError(
            f'inlet_pressure_pa={p.inlet_pressure_pa!r} is not allowed with manifold_pressure_pa='
            f'{p.manifold_pressure_pa!r}: the difference must be within 0 and '
            f'{MAX_WORKING_PRESSURE_DIFFERENCE_PA:g} Pa (Table 1 max. working pressure)')
    for k in range(11):
        x_m = p.stroke_m * k / 10
        inductance_h = (p.inductance_at_seat_h + p.inductance_gradient_h_per_m * x_m
                        + p.inductance_gradient_slope_h_per_m2 * x_m * x_m / 2
                        + p.inductance_gradient_curvature_h_per_m3 * x_m ** 3 / 3)
        if inductance_h <= 0.0:
            raise ParameterError(
                f'inductance_at_seat_h={p.inductance_at_seat_h!r} is not allowed with these '
                f'Eq. 9 coefficients: L(x) = {inductance_h:.3g} H <= 0 at x = {x_m:.3g} m')


def params_from_mapping(values: Mapping[str, Any], *, base: InjectorParams | None = None,
                        ignore: frozenset[str] = frozenset(), where: str = '') -> InjectorParams:
    """Build parameters from a flat mapping; every schema key must be present unless ``base``
    supplies it. Keys in ``ignore`` (node settings) are skipped; any other key is an error."""
    context = f' in {where}' if where else ''
    unknown = sorted(set(values) - set(PARAMETER_NAMES) - ignore)
    if unknown:
        raise ParameterError(f'unknown parameter {unknown[0]!r}{context}; known: '
                             + ', '.join(PARAMETER_NAMES))
    chosen = {k: v for k, v in values.items() if k in PARAMETER_FIELDS}
    if base is None:
        missing = [name for name in PARAMETER_NAMES if name not in chosen]
        if missing:
            raise ParameterError(f'missing parameter {missing[0]!r}{context}')
        base = InjectorParams()
    for name, value in chosen.items():
        if isinstance(value, int) and not isinstance(value, bool) and 'choices' not in \
                PARAMETER_FIELDS[name].metadata:
            chosen[name] = float(value)
    try:
        return dataclasses.replace(base, **chosen)
    except ParameterError as error:
        raise ParameterError(f'{error}{context}') from None


def read_ros_params_file(path: str | Path) -> dict[str, Any]:
    """The ``ros__parameters`` mapping of a ROS 2 params file with one node entry (``/**:``
    or a node name). A file with several is refused: which of them a node applies depends on
    its name and namespace, which a file read on its own does not have."""
    import yaml

    path = Path(path)
    try:
        document = yaml.safe_load(path.read_text())
    except FileNotFoundError:
        raise ParameterError(f'params file {path} does not exist') from None
    except yaml.YAMLError as error:
        raise ParameterError(f'params file {path} is not valid YAML: {error}') from None
    if not isinstance(document, dict) or not document:
        raise ParameterError(f'params file {path}: expected a mapping of node name to '
                             "{'ros__parameters': {...}}")
    if len(document) > 1:
        raise ParameterError(f'params file {path}: {len(document)} node entries '
                             f'({", ".join(map(repr, document))}); expected one (e.g. /**:)')
    node_name, entry = next(iter(document.items()))
    if not isinstance(entry, dict) or not isinstance(entry.get('ros__parameters'), dict):
        raise ParameterError(f'params file {path}: entry {node_name!r} has no '
                             "'ros__parameters' mapping")
    return dict(entry['ros__parameters'])


def load_params_file(path: str | Path, *, ignore: frozenset[str] = frozenset()
                     ) -> InjectorParams:
    """Load and validate the model parameters of a ROS 2 params file (all keys required)."""
    return params_from_mapping(read_ros_params_file(path), ignore=ignore, where=str(path))


def render_params_file(p: InjectorParams, sources: Mapping[str, str] | None = None) -> str:
    """``p`` as a commented ROS 2 params file (how config/valtek_type30.yaml is made);
    ``sources``: field name -> source, in place of the schema's (values fitted by a tool)."""
    lines = ['# Valtek Rail Type 30 low-pressure gas injector, as in Szpica & Kusznier (2020).',
             '# ROS 2 params file: `ros2 run injector_sim node --ros-args --params-file <this>`;',
             '# the CLI reads it too (`python -m injector_sim simulate --params <this file>`).',
             '# Each value cites its source; "identified" values are derived in docs/model.md.',
             '# Generated by injector_sim.model.params.render_params_file(InjectorParams()).',
             '/**:', '  ros__parameters:']
    for f in dataclasses.fields(p):
        meta = f.metadata
        unit = f' [{meta["unit"]}]' if meta.get('unit') else ''
        source = (sources or {}).get(f.name, meta['source'])
        lines.append(f'    # {meta["description"]}{unit}; source: {source}')
        value = getattr(p, f.name)
        lines.append(f"    {f.name}: '{value}'" if isinstance(value, str)
                     else f'    {f.name}: {_yaml_float(value)}')
    return '\n'.join(lines) + '\n'


def _yaml_float(value: float) -> str:
    """``repr`` of a float, with a '.' in the mantissa: YAML 1.1 (PyYAML) reads 1e-06 as a
    string, 1.0e-06 as a float."""
    text = repr(value)
    mantissa, e, exponent = text.partition('e')
    if e and '.' not in mantissa:
        return f'{mantissa}.0e{exponent}'
    return text
