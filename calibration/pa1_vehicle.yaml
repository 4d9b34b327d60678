# drogue vehicle description: the geometry that the tracker, the synthetic film
# generator and the simulator share (body frame B: origin at the CG, x_B along the
# symmetry axis toward the apex and the drogues).
format: drogue.vehicle/1
name: Orion PA-1 crew module under two drogues
chutes:
  - name: chute1
    attach_point_body_m: [1.55, 0.35, -0.20]
    trailing_distance_m: 32.0
    inflated_diameter_m: 4.7
    vent_diameter_m: 0.55
    suspension_line_length_m: 7.0
    gores: 24
  - name: chute2
    attach_point_body_m: [1.55, -0.35, -0.20]
    trailing_distance_m: 32.0
    inflated_diameter_m: 4.7
    vent_diameter_m: 0.55
    suspension_line_length_m: 7.0
    gores: 24
sources:
  attach_point_body_m: >-
    estimate: on the forward bay, either side of the symmetry plane; the PA-1 attach
    points are not public.
  trailing_distance_m: >-
    estimate: riser plus suspension lines plus canopy, attach point to vent, for 23 ft
    drogues; not public.
  inflated_diameter_m: >-
    estimate: 0.67 of the 23 ft (7.01 m) nominal diameter the paper gives, typical of
    conical ribbon canopies.
  vent_diameter_m: estimate, about 8 % of the nominal diameter.
  suspension_line_length_m: estimate, about one nominal diameter.
  gores: estimate, typical for a 23 ft conical ribbon drogue.
