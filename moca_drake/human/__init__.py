"""The human side: the body model, SESC and CoP (Locomotion), the virtual torques (Eq. 16), EMG
processing and the tele-impedance (Eq. 17), the mode switch, the motion planner, the plausibility
gate and the operator watchdog, the synthetic operator, and the human side of Fig. 2 in one call
(AddHumanSide). Nothing here reads a file or a socket: that is moca_drake.devices."""
