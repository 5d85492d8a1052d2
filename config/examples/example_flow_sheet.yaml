# Synthetic flow-bench sheet of the example injector (not the shipped Valtek parameters):
# InjectorParams defaults with coil_resistance_ohm=3.4, inductance_at_seat_h=0.0128, seat_area_m2=9.2e-06, spring_stiffness_n_per_m=735.0, plunger_mass_kg=0.0056, discharge_coefficient=0.72;
# values with noise of 0.3 tolerance (rms), rounded to 4 digits.
# Regenerate: python -m injector_sim.analysis.examples (seed 2020).
# Fitted with example_trace.csv: docs/identification.md, "The workflow".
injector: example LPG injector (synthetic)
conditions: {supply_voltage: 12 V, inlet_pressure: 2 bar, manifold_pressure: 1 bar}
targets:
- {quantity: static_flow, tolerance: 2 %, value: 1.714 g/s}
- quantity: injected_mass
  tolerance: 2 %
  at: {pulse_width: 4 ms}
  value: 3.405 mg
- quantity: injected_mass
  tolerance: 2 %
  at: {pulse_width: 6 ms}
  value: 6.735 mg
