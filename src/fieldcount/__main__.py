"""``python -m fieldcount``."""

from .cli import main

main()
