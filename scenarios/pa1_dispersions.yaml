# drogue dispersions: the default Monte Carlo of the pa1 scenario (`drogue simulate pa1 --monte-carlo N`).
# Each sigma says where it comes from in `sources` below: how well each number of pa1.yaml is known
# (the scenario's own sources say what the number is). Offsets are added to the scenario's values;
# a fraction multiplies them.
format: drogue.dispersions/1
seed: 1
dispersions:
  capsule.mass_kg: {normal_fraction: 0.02}
  capsule.inertia_kg_m2.0: {normal_fraction: 0.10}
  capsule.inertia_kg_m2.1: {normal_fraction: 0.10}
  capsule.inertia_kg_m2.2: {normal_fraction: 0.10}
  aero.cm_factor: {normal_fraction: 0.15}
  aero.cmq_factor: {uniform: [-0.5, 0.5]}
  chutes.0.cds_m2: {normal_fraction: 0.05}
  chutes.1.cds_m2: {normal_fraction: 0.05}
  initial.drogue_pitch_deg: {normal: 2.0}
  initial.drogue_yaw_deg: {normal: 2.0}
  initial.body_rates_deg_s.1: {normal: 5.0}
  initial.body_rates_deg_s.2: {normal: 5.0}
  wind.velocity_m_s.0: {normal: 2.0}
  wind.velocity_m_s.1: {normal: 2.0}
sources:
  capsule.mass_kg: >-
    estimate: a flight article weighed before flight is known to about 1-2 %; 2 % (one sigma) covers the
    propellant and ballast the issue's "about 8.5 t" leaves open.
  capsule.inertia_kg_m2: >-
    estimate: pa1.yaml's inertias are Apollo's scaled and lowered 20-30 % to give the flight's period; 10 %
    (one sigma) on each axis is the spread that scaling leaves, short of the 20-30 % adjustment itself.
  aero.cm_factor: >-
    estimate: subsonic capsule static moment tables carry 10-20 % uncertainty in the usual aerodynamic
    databases; 15 % (one sigma) on the whole table.
  aero.cmq_factor: >-
    estimate: Cm_q is the least known aerodynamic coefficient of a blunt capsule (the paper: dynamically
    unstable near 0 deg); a uniform factor of 0.5 to 1.5 on the table.
  chutes.cds_m2: >-
    the issue's conical-ribbon CD0 range, 0.50-0.55 about the scenario's 0.53: about 5 % (one sigma), each
    drogue drawn on its own.
  initial.drogue_pitch_deg: >-
    estimate: the start's drogue angles, when not matched to a film, are known to a few degrees; 2 deg (one sigma).
  initial.drogue_yaw_deg: as initial.drogue_pitch_deg.
  initial.body_rates_deg_s: >-
    estimate: the pitch and yaw rates at drogue deployment, 5 deg/s (one sigma) about the scenario's coning start.
  wind.velocity_m_s: >-
    estimate: the light wind of pa1.yaml, 2 m/s (one sigma) on each horizontal component.
