"""The tracking stage, one subpackage a step of the film's way to a tracked run:

- :mod:`~drogue.tracking.frames`: the film decoded to frames, with the telecine's fields and duplicates told;
- :mod:`~drogue.tracking.vent`: one vent measured on one frame (its geometry on the image, the edge of its
  hole, the film's structure and noise, the canopy's symmetry, the correlation match and its uncertainty);
- :mod:`~drogue.tracking.finding`: where the vents are when no track says (the detector, the confirmed start,
  the re-acquisition of a lost vent);
- :mod:`~drogue.tracking.following`: every vent followed frame by frame, and the forward-backward check;
- :mod:`~drogue.tracking.canopy`: the canopy's own state from its rim;
- :mod:`~drogue.tracking.correction`: hand marks and the track re-run through them.

Beside them, the records every step shares (:mod:`~drogue.tracking.status`, :mod:`~drogue.tracking.options`,
:mod:`~drogue.tracking.results`), the attach-point angles (:mod:`~drogue.tracking.attach_angles`), the run file
written (:mod:`~drogue.tracking.writer`), and :mod:`~drogue.tracking.pipeline`, which strings them together with the
BET sync."""
