"""The tracking stages: frames (:mod:`~drogue.tracking.video`), detect (:mod:`~drogue.tracking.detect`), correlate
(:mod:`~drogue.tracking.correlate`, with the vent geometry of :mod:`~drogue.tracking.geometry`, the re-acquisition of
lost vents in :mod:`~drogue.tracking.reacquire` and the forward-backward check in :mod:`~drogue.tracking.backward`).
:mod:`drogue.track` strings them together with the angles and the BET sync into a run file."""
