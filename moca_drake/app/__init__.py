"""The applications: scenarios (their files, their runs, their metrics), sweeps, the fault matrix,
the LCM runners (lcm-sim and the controller's side), the locomotion demo, the numba kernels'
compile-ahead, and the command line (moca-drake)."""
