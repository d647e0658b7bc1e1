"""``python -m clutchcal`` runs the command-line interface."""

from clutchcal.cli import main

main()
