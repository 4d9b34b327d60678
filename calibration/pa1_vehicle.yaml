# drogue vehicle description: the geometry that the tracker, the synthetic film
# generator and the simulator share (body frame B: origin at the CG, x_B along the
# symmetry axis toward the apex and the drogues).
format: drogue.vehicle/1
name: Orion PA-1 crew module under two drogues
chutes:
  - name: chute1
    attach_point_body_m: [1.40, 0.30, 0.75]
    trailing_distance_m: 32.0
    inflated_diameter_m: 4.7
    vent_diameter_m: 0.55
    suspension_line_length_m: 7.0
    gores: 24
  - name: chute2
    attach_point_body_m: [1.40, -0.30, 0.75]
    trailing_distance_m: 32.0
    inflated_diameter_m: 4.7
    vent_diameter_m: 0.55
    suspension_line_length_m: 7.0
    gores: 24
sources:
  attach_point_body_m: >-
    estimate: on the forward bay, either side of the symmetry plane, 0.75 m off the
    axis toward +z_B. The PA-1 attach points are not public; in steady flight the
    drogues' line of pull passes near the CG, so the flight's mean drogue pitch of
    about 27 deg puts the attach points about 27 deg off the axis as seen from the CG
    (atan(0.75 / 1.40) = 28 deg).
  trailing_distance_m: >-
    estimate: riser plus suspension lines plus canopy, attach point to vent, for 23 ft
    drogues; not public.
  inflated_diameter_m: >-
    estimate: 0.67 of the 23 ft (7.01 m) nominal diameter the paper gives, typical of
    conical ribbon canopies.
  vent_diameter_m: estimate, about 8 % of the nominal diameter.
  suspension_line_length_m: estimate, about one nominal diameter.
  gores: estimate, typical for a 23 ft conical ribbon drogue.
