# The maker's declared times as a datasheet: Szpica & Kusznier (2020), Table 1 (Valtek's
# data: coil resistance 3 ohm, opening time 3.4 ms, closing time 2.2 ms), taken at the paper's
# case (5 ms at 12 V, 2 bar rail, 1 bar manifold: Table 1 states no conditions). Given to two
# digits: tolerance 0.05 ms. `python -m injector_sim identify --datasheet
# config/examples/maker_table1.yaml --params config/examples/valtek_type30_extended.yaml
# --priors` is the extended preset's fit to the maker (docs/model.md, "The default by evidence").
injector: Valtek Rail Type 30 (maker's data, Table 1 of Szpica & Kusznier 2020)
conditions: {supply_voltage: 12 V, inlet_pressure: 2 bar, manifold_pressure: 1 bar,
             pulse_width: 5 ms}
targets:
- {quantity: coil_resistance, value: 3 ohm, tolerance: 0.1 ohm, source: Table 1}
- {quantity: full_open, value: 3.4 ms, tolerance: 0.05 ms, source: Table 1 (opening time)}
- {quantity: full_close, value: 2.2 ms, tolerance: 0.05 ms, source: Table 1 (closing time)}
