"""``python -m lapkit`` runs the command line."""

from lapkit.cli import main

main()
