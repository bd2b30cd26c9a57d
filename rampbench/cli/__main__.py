"""``python -m rampbench.cli``."""

from rampbench.cli import main

main()
