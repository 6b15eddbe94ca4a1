"""MOCA-Drake: a Drake simulation of the MOCA loco-manipulation teleoperation framework.

Wu, Balatti, Lorenzini, Zhao, Kim, Ajoudani, "A Teleoperation Interface for Loco-Manipulation
Control of Mobile Collaborative Robotic Assistant", IEEE RA-L 4(4), 2019.
"""

__version__ = "0.1.0"
