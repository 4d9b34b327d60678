# drogue scenario: the Orion Pad Abort 1 crew module under its two drogues, BET 13:00:26.0 to 13:00:30.0
# (6 May 2010). Representative, not the flight's data: every number says where it comes from in
# `sources` below (the paper, the issue, Apollo scaled, or an estimate tuned to the flight's character:
# an oscillation period of about 2.1 s, coning, drogue pitch about 10 to 45 deg and yaw within +-30 deg). The
# mean drogue pitch is set by where the attach points are seen from the CG (the drogues' line of pull passes
# near it): the shared vehicle file puts them 28 deg off the axis for that reason.
format: drogue.scenario/1
name: pa1
vehicle_file: pa1_vehicle.yaml          # attach points, trailing distance, canopy size: shared with the tracker
dispersions_file: pa1_dispersions.yaml  # what `drogue simulate pa1 --monte-carlo N` disperses unless --disperse says otherwise
capsule:
  mass_kg: 8500.0
  inertia_kg_m2: [15400.0, 11800.0, 11800.0]   # about x_B (roll), y_B, z_B
  reference_area_m2: 19.87                      # pi (5.03 m / 2)^2
  reference_length_m: 5.03                      # heat-shield diameter (the Cm_q reference too)
aero:
  moment_reference_point_body_m: [0.0, 0.0, 0.15]
  total_aoa_deg: [0.0, 10.0, 20.0, 30.0, 40.0, 60.0, 90.0, 120.0, 150.0, 180.0]
  ca:  [1.25, 1.23, 1.18, 1.10, 1.00, 0.75, 0.30, -0.30, -0.70, -0.80]
  cn:  [0.00, 0.03, 0.06, 0.08, 0.10, 0.12, 0.10, 0.06, 0.03, 0.00]
  cm:  [0.000, -0.020, -0.040, -0.060, -0.080, -0.110, -0.100, -0.060, -0.020, 0.000]
  cmq: [0.20, 0.12, 0.00, -0.05, -0.10, -0.15, -0.15, -0.10, -0.05, 0.00]
chutes:
  - name: chute1
    cds_m2: 20.4
    wake_q_ratio: 1.0
    mass_kg: 25.0
    added_mass_coefficient: 1.0
    riser_stiffness_n_per_m: 12000.0
    riser_damping_n_s_per_m: 600.0
  - name: chute2
    cds_m2: 20.4
    wake_q_ratio: 1.0
    mass_kg: 25.0
    added_mass_coefficient: 1.0
    riser_stiffness_n_per_m: 12000.0
    riser_damping_n_s_per_m: 600.0
initial:
  bet: "13:00:26.000"
  altitude_m: 2700.0
  velocity_m_s: [0.0, 45.0, -50.0]      # east, north, up
  drogue_pitch_deg: 45.0
  drogue_yaw_deg: 0.0
  roll_deg: 0.0
  body_rates_deg_s: [0.0, 0.0, 105.0]
wind:
  velocity_m_s: [2.0, -1.0, 0.0]
environment:
  gravity_m_s2: 9.80665
integration:
  method: rk4
  step_s: 0.02
  duration_s: 4.0
  output_rate_hz: 200.0
sources:
  capsule.mass_kg: the issue ("about 8.5 t"); the paper says "flight representative mass properties" without numbers.
  capsule.inertia_kg_m2: >-
    estimate: Apollo's command module (5,857 kg, 3.91 m: about 8,000 / 7,100 / 6,400 kg m^2) scaled by
    mass times diameter squared (x2.4) gives 19,200 / 17,050 / 15,370; all three are lowered by 20-30 %
    (to 15,400 / 11,800 / 11,800) so that the pitch period is the flight's 2.1 s with the other estimates:
    the inertia is the least known of them.
  capsule.reference_area_m2: the 5.03 m Orion heat-shield diameter (the issue).
  aero: >-
    estimate: representative subsonic blunt-capsule tables (axial force about 1.25 heat shield first,
    weak static stability, about -0.11 per rad, so that the drogues set the trim, a dynamically unstable
    Cm_q near 0 deg as the paper and the Orion literature describe); the moment reference point 15 cm
    off the axis stands for the CG offset.
  chutes.cds_m2: >-
    the paper's two 23 ft (7.01 m, 38.6 m^2) drogues with a conical-ribbon CD0 of 0.53 (the issue: 0.5-0.55).
  chutes.mass_kg: estimate for a 23 ft ribbon drogue with its risers.
  chutes.added_mass_coefficient: >-
    estimate: the two-body drogue carries its enclosed air (a hemisphere of the inflated diameter) and as
    much again as added mass.
  chutes.riser_stiffness_n_per_m: estimate for nylon risers and lines of 32 m stretching about 5 % at 20 kN.
  initial: >-
    estimate: BET 13:00:26.0 is 0.5 s before the paper's analysis window (26.493-29.993); altitude and
    velocity (67 m/s) typical of PA-1 shortly after drogue deployment near apogee; the drogues start 45 deg
    off the body axis in pitch and the yaw rate starts the coning.
  wind: estimate, a light wind.
