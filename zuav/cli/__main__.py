"""``python -m zuav.cli``: the `zuav` command."""

from zuav.cli import main

main()
