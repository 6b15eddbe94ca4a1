"""Robot-side control: the impedance mathematics and compiled laws, the whole-body (Eq. 7-15) and
arm Cartesian impedance controllers, the base admittance (Eq. 5), the external-torque observer,
the collision reflex, the controllers' model of the robot (evaluated once per tick for all), and
the robot side of Fig. 2 in one call (AddRobotSide)."""
