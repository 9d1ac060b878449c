"""``python -m lmc`` = ``lmc``."""
from lmc.cli import main

raise SystemExit(main())
