"""The PA-1 flight's film facts, in one place: where the bundled film, the tracker's defaults and
the synthetic films take them from (docs/conventions.md, Time).

The on-board 16 mm camera ran at 200 frames/s; the film's clock read 01:39:31.355 when the drogues
came into view (the paper's "drogues in view" pair), and the paper's offset sync is
BET = film time + 11:20:54.890.
"""

from __future__ import annotations

from drogue.timebase import parse_clock

#: The film's rate, frames/s.
FPS = 200.0

#: Film time of the first frame (the drogues in view), as a timecode and in seconds.
FILM_START = "01:39:31.355"
FILM_START_S = parse_clock(FILM_START)

#: The paper's offset sync: BET = film time + this (a timecode, and seconds), and as a ``--sync`` text.
BET_MINUS_FILM = "11:20:54.890"
BET_MINUS_FILM_S = parse_clock(BET_MINUS_FILM)
SYNC = f"BET=film+{BET_MINUS_FILM}"
