# Valtek Rail Type 30 low-pressure gas injector: the case of Szpica & Kusznier (2020).
# ROS 2 params file: `ros2 run injector_sim node --ros-args --params-file <this file>`;
# the CLI reads it too (`python -m injector_sim simulate --params <this file>`).
# Each value cites its source; "identified" values are derived in docs/model.md.
/**:
  ros__parameters:
    # mass of the piston and needle [kg]; source: Table 2
    plunger_mass_kg: 0.005
    # plunger displacement from seat to stop [m]; source: Table 1
    stroke_m: 0.0004
    # coil resistance [ohm]; source: Table 1, Table 2
    coil_resistance_ohm: 3.0
    # coil inductance with the plunger seated, L(0) [H]; source: identified, see docs/model.md
    inductance_at_seat_h: 0.010392
    # dL/dx at the seat (Eq. 9 constant) [H/m]; source: Eq. 9
    inductance_gradient_h_per_m: 0.99
    # linear coefficient of dL/dx [H/m^2]; source: Eq. 9
    inductance_gradient_slope_h_per_m2: 10355.6
    # quadratic coefficient of dL/dx [H/m^3]; source: Eq. 9
    inductance_gradient_curvature_h_per_m3: -21000000.0
    # pressure spring stiffness [N/m]; source: Fig. 4
    spring_stiffness_n_per_m: 832.83
    # initial tension of the spring x0, as a compression length [m]; source: Table 2
    spring_preload_m: 0.00075
    # mu_s; source: Table 2
    static_friction_coefficient: 0.61
    # mu_k; source: Table 2
    kinetic_friction_coefficient: 0.47
    # mu_v [N s/m]; source: Table 2
    viscous_friction_n_s_per_m: 0.009
    # c_d of the plunger; source: Table 2
    drag_coefficient: 1.0
    # characteristic frontal area of the plunger for aerodynamic drag [m^2]; source: Table 2 (A = A1)
    frontal_area_m2: 3.256e-05
    # rho [kg/m^3]; source: Table 2
    air_density_kg_per_m3: 1.2
    # gravitational acceleration giving the normal force F_N = m g [m/s^2]; source: Table 2 (F_N = m g)
    gravity_m_per_s2: 9.81
    # effective area on which the rail-to-manifold pressure difference presses the seated plunger (Eq. 5, corrected) [m^2]; source: identified, see docs/model.md
    seat_area_m2: 1.0618e-05
    # absolute gas pressure p1 [Pa]; source: Table 2 (p1 = 1e5 Pa + p2)
    inlet_pressure_pa: 200000.0
    # absolute inlet manifold pressure p2 [Pa]; source: Table 2 (p2)
    manifold_pressure_pa: 100000.0
    # supply voltage applied while the driver switch is on [V]; source: Sec. 4, Table 2 (U = 12 V)
    supply_voltage_v: 12.0
    # drive circuit: collapse, freewheel, flyback, peak_hold; source: Sec. 4 and Fig. 6 (phase D)
    driver: 'collapse'
    # clamp voltage across the coil after switch-off (driver=flyback) [V]; source: assumed: typical low-side injector driver clamp
    flyback_clamp_voltage_v: 40.0
    # duty of the PWM hold phase (driver=peak_hold); source: Szpica (2016), cited in Sec. 1
    pwm_hold_duty: 0.5
    # PWM frequency of the hold phase (driver=peak_hold) [Hz]; source: assumed
    pwm_frequency_hz: 1000.0
    # full-voltage phase before PWM hold starts (driver=peak_hold) [s]; source: assumed: about the full opening time
    peak_duration_s: 0.0035
