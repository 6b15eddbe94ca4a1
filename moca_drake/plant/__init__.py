"""The simulated hardware: the MOCA plant (AddMocaPlant: the robot in a task scene, a discrete SAP
MultibodyPlant), the servos and the robot's own firmware stand-ins (the base velocity interface,
the SoftHand driver) that are hardware on the real robot, the controllers' plant (the hand lumped,
the Panda's torque limits), the models' files and names, the grasp, and the sleeping scene bodies."""
