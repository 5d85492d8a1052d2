# Synthetic datasheet of the example injector (not the shipped Valtek parameters):
# InjectorParams defaults with coil_resistance_ohm=3.4, inductance_at_seat_h=0.0128, seat_area_m2=9.2e-06, spring_stiffness_n_per_m=735.0, plunger_mass_kg=0.0056, discharge_coefficient=0.72;
# values with noise of 0.3 tolerance (rms), rounded to 3 digits.
# Regenerate: python -m injector_sim.analysis.examples (seed 2020).
# Format: docs/identification.md. Pressures are absolute.
injector: example LPG injector (synthetic)
conditions: {supply_voltage: 12 V, inlet_pressure: 2 bar, manifold_pressure: 1 bar}
targets:
- {quantity: coil_resistance, tolerance: 0.05 ohm, value: 3.42 ohm}
- {quantity: static_flow, tolerance: 2 %, value: 1.71 g/s}
- quantity: dead_time
  tolerance: 0.03 ms
  points:
  - at: {supply_voltage: 10 V, inlet_pressure: 1.5 bar}
    value: 2.36 ms
  - at: {supply_voltage: 12 V, inlet_pressure: 1.5 bar}
    value: 1.69 ms
  - at: {supply_voltage: 14 V, inlet_pressure: 1.5 bar}
    value: 1.28 ms
  - at: {supply_voltage: 10 V, inlet_pressure: 2 bar}
    value: 2.92 ms
  - at: {supply_voltage: 12 V, inlet_pressure: 2 bar}
    value: 2.06 ms
  - at: {supply_voltage: 14 V, inlet_pressure: 2 bar}
    value: 1.53 ms
  - at: {supply_voltage: 10 V, inlet_pressure: 2.5 bar}
    value: 3.63 ms
  - at: {supply_voltage: 12 V, inlet_pressure: 2.5 bar}
    value: 2.5 ms
  - at: {supply_voltage: 14 V, inlet_pressure: 2.5 bar}
    value: 1.81 ms
- {quantity: full_open, tolerance: 0.05 ms, value: 4.06 ms}
- {quantity: full_close, tolerance: 0.05 ms, value: 2.42 ms}
- quantity: injected_mass
  tolerance: 2 %
  points:
  - at: {pulse_width: 3 ms}
    value: 0.363 mg
  - at: {pulse_width: 5 ms}
    value: 5.02 mg
  - at: {pulse_width: 8 ms}
    value: 10.1 mg
