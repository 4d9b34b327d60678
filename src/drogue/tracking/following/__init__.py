"""Every vent followed frame by frame, with the identity guard and the re-acquisition of lost vents
(:mod:`~drogue.tracking.following.trackers`), and each finished segment tracked back to check it
(:mod:`~drogue.tracking.following.backward`)."""
