"""``python -m lmc_sim_bridge.cli`` = ``lmc``."""
from lmc_sim_bridge.cli import main

raise SystemExit(main())
