"""SOE builder: spec (spec.py), per-speed boundaries (boundary.py), sweep executors (sweep.py),
versioned table (table.py), plots (plot.py), the ``subeps soe`` command (cli.py) and its
benchmark (bench.py). The casualty scenarios themselves live in ``sim.casualty``."""
