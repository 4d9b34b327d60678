"""``python -m drogue.cli``: the ``drogue`` command."""

from drogue.cli import main

main()
