"""The tracking stages: frames (:mod:`~drogue.tracking.video`), the start (:mod:`~drogue.tracking.start`, with the
detector of :mod:`~drogue.tracking.detect`), correlate (:mod:`~drogue.tracking.correlate`, with the vent geometry of
:mod:`~drogue.tracking.geometry`, the re-acquisition of lost vents in :mod:`~drogue.tracking.reacquire` and the
forward-backward check in :mod:`~drogue.tracking.backward`), the attach-point angles
(:mod:`~drogue.tracking.attach_angles`). :mod:`~drogue.tracking.pipeline` strings them together with the BET sync
into a run file, which :mod:`~drogue.tracking.writer` writes."""
