# The paper's own numbers as a datasheet: Szpica & Kusznier (2020), Table 1 (coil resistance),
# Sec. 5 (opening delay t_ro) and Table 3 (calculated full opening t_fo and full closing t_fc),
# for the 5 ms pulse at 12 V with 2 bar rail and 1 bar manifold pressure (Table 2).
# `python -m injector_sim identify --datasheet config/examples/paper_table3.yaml` fits the two
# values the paper leaves open and gives the shipped config/valtek_type30.yaml values back
# (docs/identification.md). Times are printed to 0.01 ms in the paper: tolerance 0.005 ms;
# t_fc is read off a graph (Sec. 5): 0.05 ms.
injector: Valtek Rail Type 30 (Szpica & Kusznier 2020)
conditions: {supply_voltage: 12 V, inlet_pressure: 2 bar, manifold_pressure: 1 bar,
             pulse_width: 5 ms}
free: [inductance_at_seat_h, seat_area_m2]
bounds: {inductance_at_seat_h: [2 mH, 40 mH], seat_area_m2: [1 mm^2, 40 mm^2]}
targets:
- {quantity: coil_resistance, value: 3 ohm, tolerance: 0.1 ohm, source: Table 1}
- {quantity: opening_delay, value: 2.17 ms, tolerance: 0.005 ms, source: Sec. 5 (t_ro)}
- {quantity: full_open, value: 3.47 ms, tolerance: 0.005 ms, source: Table 3 (calculated)}
- {quantity: full_close, value: 2.15 ms, tolerance: 0.05 ms, source: Table 3 (from a graph)}
