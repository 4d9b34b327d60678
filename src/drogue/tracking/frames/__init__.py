"""Decoding: the film's frames in order, each with its film frame number (:mod:`~drogue.tracking.frames.video`),
and the telecine's duplicated frames and split fields told from the film's own (:mod:`~drogue.tracking.frames.telecine`)."""
