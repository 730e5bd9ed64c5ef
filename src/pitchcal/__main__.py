"""``python -m pitchcal``: the command line (as the ``pitchcal`` script)."""

from pitchcal.cli import main

main()
