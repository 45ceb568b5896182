"""Studies on top of the simulation: metrics, sweeps, gradient tuning, the paper's
experiments, and the TOML study files that drive them."""
