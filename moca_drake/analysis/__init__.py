"""What the runs measure and report, outside the loop: the monitors (sensors of the simulation),
the signal log, the metrics, the paper's claims beside them, and the figures."""
